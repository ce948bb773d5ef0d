"""kbt show: draw a tree, optionally with a trace's tick or a coverage on it."""

from __future__ import annotations

import click

from kbt.errors import UsageError
from kbt.io import read_tree, write_output
from kbt.show import rich_tree, to_dot

from .common import stdout_console, tree_file


@click.command()
@tree_file
@click.option("--dot", is_flag=True, help="Print Graphviz dot text instead (pipe to `dot -Tpng`).")
@click.option("--status", "status_file", metavar="FILE",
              help="Draw node statuses on the tree: a trace (kbt trace --json, with --tick) or a coverage "
                   "(kbt sim --coverage --json).")
@click.option("--tick", type=int, help="With a trace: the tick to show (its tick number).")
def show(file: str, dot: bool, status_file: str | None, tick: int | None) -> None:
    """Draw a tree in the terminal, or as Graphviz with --dot."""
    tree = read_tree(file)
    if dot:
        if status_file:
            raise UsageError("--dot and --status: choose one")
        write_output(None, to_dot(tree))
        return
    if status_file is None:
        if tick is not None:
            raise UsageError("--tick needs --status TRACE.jsonl")
        stdout_console().print(rich_tree(tree))
        return
    from kbt.io import read_text
    from kbt.status import notes_from_file

    if file == "-" and status_file == "-":
        raise UsageError("the tree and --status cannot both be '-' (stdin)")

    source, text = read_text(status_file)
    notes, missing, title = notes_from_file(tree, text, source, tick)
    console = stdout_console()
    console.print(title)
    console.print(rich_tree(tree, notes, missing=missing, prune=title.startswith("tick")))

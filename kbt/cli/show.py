"""kbt show: draw a tree."""

from __future__ import annotations

import click

from kbt.io import read_tree, write_output
from kbt.show import rich_tree, to_dot

from .common import stdout_console, tree_file


@click.command()
@tree_file
@click.option("--dot", is_flag=True, help="Print Graphviz dot text instead (pipe to `dot -Tpng`).")
def show(file: str, dot: bool) -> None:
    """Draw a tree in the terminal, or as Graphviz with --dot."""
    tree = read_tree(file)
    if dot:
        write_output(None, to_dot(tree))
    else:
        stdout_console().print(rich_tree(tree))

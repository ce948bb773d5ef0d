"""kbt simplify: prune a tree without changing what the robot does."""

from __future__ import annotations

import click

from kbt.comments import split_header, with_header
from kbt.format import format_tree
from kbt.io import read_text, write_output
from kbt.simplify import explain_text

from .common import json_option, print_json, tree_file


@click.command()
@tree_file
@click.option("-o", "--output", "out", metavar="OUT",
              help="Write the simplified tree to OUT (atomically) instead of standard output.")
@click.option("--explain", "show_reasons", is_flag=True,
              help="List every rewrite ('line N: reason') and a before/after summary on stderr.")
@click.option("--assume-ranges", is_flag=True,
              help="Also rely on the sensor ranges: received_signal, detected_food, carrying_food "
                   "are 0 or 1; density >= 0.")
@click.option("--compact", is_flag=True, help="One line instead of the paper's indented layout.")
@json_option
def simplify(file: str, out: str | None, show_reasons: bool, assume_ranges: bool, compact: bool,
             as_json: bool) -> None:
    """Prune a tree without changing what the robot does; print it in canonical form.

    The header (comment lines above the tree) is kept, as kbt fmt keeps it."""
    source, text = read_text(file)
    result = explain_text(text, source, assume_ranges)
    tree_text = format_tree(result.tree, compact=compact)
    # The header (the comment lines above the tree: best.bt's fitness, seed, command) is kept, as fmt does.
    text_out = with_header(split_header(text)[0], tree_text)
    if out is not None:
        write_output(out, text_out)
    if as_json:
        print_json({"source": source, "tree": tree_text, **result.as_dict()})
    elif out is None:
        write_output(None, text_out)
    if show_reasons:
        for r in result.rewrites:
            click.echo(f"line {r.line}: {r.reason}", err=True)
        if not result.rewrites:
            click.echo("no rewrites: nothing to simplify", err=True)
        for a in result.assumptions:
            click.echo(f"assumed (--assume-ranges): {a}", err=True)
        click.echo(f"before: {result.before}", err=True)
        click.echo(f"after:  {result.after}", err=True)

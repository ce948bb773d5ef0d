"""kbt fmt: print or rewrite tree files in canonical form."""

from __future__ import annotations

import sys

import click

from kbt.comments import split_header, with_header
from kbt.errors import UsageError
from kbt.format import format_tree
from kbt.io import read_text, write_atomic
from kbt.parse import parse_tree

from .common import tree_files


@click.command()
@tree_files
@click.option("--compact", is_flag=True, help="One line instead of the paper's indented layout.")
@click.option("--check", is_flag=True, help="Print nothing; exit 1 if any file is not canonical.")
@click.option("--write", "-w", "write", is_flag=True, help="Rewrite files in place (atomically).")
@click.option("--drop-comments", is_flag=True,
              help="Allow --write to drop comments inside a tree (the header above it is kept).")
def fmt(files: tuple[str, ...], compact: bool, check: bool, write: bool, drop_comments: bool) -> None:
    """Print a tree in canonical form (exit 1 with --check if not canonical)."""
    if check and write:
        raise UsageError("--check and --write: choose one")
    if not (check or write) and len(files) > 1:
        raise UsageError("give one FILE to print, or use --check or --write for several")
    if write and "-" in files:
        raise UsageError("--write rewrites files in place: it cannot take '-' (stdin)")
    failed = False
    for path in files:
        source, text = read_text(path)
        tree = parse_tree(text, source)
        header, inner = split_header(text)
        canonical = with_header(header, format_tree(tree, compact=compact))
        if check:
            if canonical != text:
                why = f" (comments inside the tree, line {inner[0]})" if inner else ""
                click.echo(f"{source}: not in canonical form{why}; run: kbt fmt --write {source}", err=True)
                failed = True
        elif write:
            if inner and not drop_comments:
                raise UsageError(
                    f"{source}:{inner[0]}: comments inside the tree would be lost; move them above "
                    "the tree (the header is kept) or pass --drop-comments"
                )
            if canonical != text:
                write_atomic(path, canonical)
                click.echo(f"reformatted {source}", err=True)
        else:
            if inner:
                click.echo(f"{source}: note: {len(inner)} comment line(s) inside the tree not shown", err=True)
            sys.stdout.write(canonical)
    if failed:
        sys.exit(1)

"""kbt fmt: print or rewrite tree files in canonical form."""

from __future__ import annotations

import sys

import click

from kbt.comments import split_header, with_header
from kbt.errors import KbtError, UsageError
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
    """Print a tree in canonical form (exit 1 with --check if not canonical).

    With --check or --write every file is handled and every problem reported; the exit code is 2 if
    any file could not be read, parsed or written, else 1 if --check found one not canonical.
    --write writes through a symbolic link to its target, keeps the file's mode, and refuses a
    read-only file or one with several hard links (replacing it would split them)."""
    if check and write:
        raise UsageError("--check and --write: choose one")
    if not (check or write) and len(files) > 1:
        raise UsageError("give one FILE to print, or use --check or --write for several")
    if write and "-" in files:
        raise UsageError("--write rewrites files in place: it cannot take '-' (stdin)")
    failed = bad = False
    for path in files:
        try:
            source, text = read_text(path)
            tree = parse_tree(text, source)
        except KbtError as err:
            if not (check or write):
                raise
            click.echo(str(err), err=True)  # report every bad file, then exit 2 (as kbt size)
            bad = True
            continue
        header, inner = split_header(text)
        canonical = with_header(header, format_tree(tree, compact=compact))
        if check:
            if canonical != text:
                why = f" (comments inside the tree, line {inner[0]})" if inner else ""
                click.echo(f"{source}: not in canonical form{why}; run: kbt fmt --write {source}", err=True)
                failed = True
        elif write:
            if inner and not drop_comments:
                click.echo(f"{source}:{inner[0]}: comments inside the tree would be lost; move them above "
                           "the tree (the header is kept) or pass --drop-comments", err=True)
                bad = True
                continue
            if canonical != text:
                try:
                    write_atomic(path, canonical, in_place=True)
                except KbtError as err:
                    click.echo(str(err), err=True)
                    bad = True
                    continue
                click.echo(f"reformatted {source}", err=True)
        else:
            if inner:
                click.echo(f"{source}: note: {len(inner)} comment line(s) inside the tree not shown", err=True)
            sys.stdout.write(canonical)
    if bad:
        sys.exit(2)
    if failed:
        sys.exit(1)

"""kbt compile: a tree as a C header for the kilobot, and the C runtime."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import click

from kbt.compile import c_header, write_runtime
from kbt.errors import UsageError
from kbt.io import read_tree, write_output

from .size import budget_options, make_budget


@click.command("compile")
@click.argument("file", metavar="FILE|-", type=str, required=False)
@click.option("-o", "--output", metavar="PATH", default=None,
              help="Write the header here (atomically) instead of stdout, e.g. bt_tree.h.")
@click.option("--name", default="bt_tree", show_default=True, help="C name of the array (and its macros).")
@click.option("--force", is_flag=True, help="Compile a tree over the kilobot's budget anyway.")
@click.option("--runtime", "runtime_dir", metavar="DIR", default=None,
              help="Write the C runtime (bt.h, bt.c) into DIR.")
@budget_options
def compile_(file: str | None, output: str | None, name: str, force: bool, runtime_dir: str | None,
             tree_budget: int, stack_budget: int, stack_per_level: int) -> None:
    """Emit a tree as a C header (uint8_t image for the kbt runtime); --runtime DIR writes the runtime."""
    if file is None and runtime_dir is None:
        raise UsageError("give a tree FILE (or '-') to compile, or --runtime DIR to write the runtime")
    if output not in (None, "-") and Path(output).is_dir():
        raise UsageError(f"-o {output}: is a directory; give the header's file name, e.g. {output}/bt_tree.h")
    header = None
    if file is not None:  # refuse a bad or oversized tree before writing anything
        tree = read_tree(file)
        source = "<stdin>" if file == "-" else file
        header = c_header(tree, source, name, make_budget(tree_budget, stack_budget, stack_per_level), force)
    if runtime_dir is not None:
        with _writing(runtime_dir):
            for path in write_runtime(runtime_dir):
                click.echo(f"wrote {path}", err=True)
    if header is not None:
        with _writing(output or "-"):
            write_output(output, header)
        if output not in (None, "-"):
            click.echo(f"wrote {output}", err=True)


@contextmanager
def _writing(path: str) -> Iterator[None]:
    """An OS error while writing `path` as one line and exit 2, not a traceback."""
    try:
        yield
    except BrokenPipeError:
        raise  # the reader of a pipeline went away: kbt's handler ends quietly (exit 0)
    except OSError as err:
        raise UsageError(f"{path}: cannot write: {err.strerror or err}") from None

"""The kbt command line: a thin adapter over the library.

Each command lives in its own module and is imported only when used, so
`kbt fmt` does not pay for loading the simulator.

Exit codes, for every command:
  0  success
  1  a check failed (fmt --check found a file not canonical, size found a
     tree over budget, ...)
  2  bad input: a malformed tree file, a wrong argument, an unreadable file
  130 interrupted (Ctrl-C)
  143 terminated (SIGTERM); temporary files are removed and workers stopped
A closed or unwritable stdin/stdout is bad input too (one line, exit 2): see kbt.cli.streams.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys

# kbt's numpy work is elementwise, one simulation per core: OpenBLAS's thread pool would only cost
# start-up time and spin on shared cores.  Set before numpy is first imported; the user's setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from kbt import __version__
from kbt.errors import KbtError, StreamError, Terminated

from .streams import catch_sigterm, flush_stdout, guard_streams, ignore_signals

# name -> "module:attribute"; one line a command.
COMMANDS = {
    "fmt": "kbt.cli.fmt:fmt",
    "show": "kbt.cli.show:show",
    "sim": "kbt.cli.sim:sim",
    "evolve": "kbt.cli.evolve:evolve",
    "plot": "kbt.cli.plot:plot",
    "report": "kbt.cli.report:report",
    "simplify": "kbt.cli.simplify:simplify",
    "size": "kbt.cli.size:size",
    "compile": "kbt.cli.compile:compile_",
    "firmware": "kbt.cli.firmware:firmware",
    "convert": "kbt.cli.convert:convert",
    "trace": "kbt.cli.trace:trace",
}


# name -> the first paragraph of its help: what `kbt --help` lists, without importing every command
# (`kbt sim` alone loads the simulator).  tests/test_startup.py checks them against the commands.
SUMMARIES = {
    "fmt": "Print a tree in canonical form (exit 1 with --check if not canonical).",
    "show": "Draw a tree in the terminal, or as Graphviz with --dot.",
    "sim": "Simulate a tree over many runs and print its fitness.",
    "evolve": "Evolve behaviour trees for the foraging task (the paper's strongly typed GP).",
    "plot": "Draw Fig 3: max fitness per generation across lineages, and the final re-evaluation.",
    "report": "Table 4 of the paper for evolution runs: one row per lineage, best first.",
    "simplify": "Prune a tree without changing what the robot does; print it in canonical form.",
    "size": "Report each tree's bytes, depth, stack and r_usage; exit 1 if any is over --max-usage.",
    "compile": "Emit a tree as a C header (uint8_t image for the kbt runtime); --runtime DIR writes the runtime.",
    "firmware": "Write a kilobot program for a tree: the paper's controller in C around it, and a Makefile.",
    "convert": "Convert a tree (.bt, BT.CPP .xml or kbt .json) to another form.",
    "trace": "Show which nodes a tree ticked each tick, what each returned, the blackboard and motors.",
}


def _available(target: str) -> bool:
    return importlib.util.find_spec(target.split(":")[0]) is not None


class _Group(click.Group):
    _listing = False  # formatting `kbt --help`'s list of commands

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name, target in COMMANDS.items() if _available(target)]

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        self._listing = True
        try:
            super().format_commands(ctx, formatter)
        finally:
            self._listing = False

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        target = COMMANDS.get(name)
        if target is None or not _available(target):
            return None
        if self._listing and name in SUMMARIES:  # a stand-in with the command's summary, for the list
            return click.Command(name, help=SUMMARIES[name])
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)

    def main(self, *args, **kwargs):
        # A process of its own (not a test harness calling main with its own streams): guard its streams,
        # and own its signals.
        own = sys.stdout is sys.__stdout__
        guard_streams()
        if own:
            catch_sigterm()
        try:
            return super().main(*args, **kwargs)
        except StreamError as err:  # while parsing the command line (--help, --version)
            click.echo(str(err), err=True)
            sys.exit(err.exit_code)
        finally:
            # The command is over: a signal now must not kill the process with its default action
            # (exit -2/-15 after the outputs are complete, or half-way through the interpreter's exit).
            if own:
                ignore_signals()
            err = flush_stdout()  # here, not at exit: a full disk must still change the exit code
            if err is not None:
                click.echo(str(err), err=True)
                sys.exit(err.exit_code)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except KbtError as err:
            click.echo(str(err), err=True)
            ctx.exit(err.exit_code)
        except Terminated as err:
            click.echo("kbt: terminated", err=True)
            _exit_after_stopped_pool(err.exit_code)
            ctx.exit(err.exit_code)
        except MemoryError:
            click.echo("kbt: out of memory (a smaller input or fewer --runs/--workers may fit)", err=True)
            ctx.exit(2)
        except BrokenPipeError:
            # The reader of a pipeline went away (`kbt fmt x | head`): not an error.
            sys.stderr.close()
            ctx.exit(0)
        except KeyboardInterrupt:
            click.echo("kbt: interrupted", err=True)
            _exit_after_stopped_pool(130)
            ctx.exit(130)


def _exit_after_stopped_pool(code: int) -> None:
    """Exit now, skipping exit hooks, if a worker pool was stopped mid-task (everything of ours is cleaned up
    by then): a worker terminated while sending a large result (`kbt sim --record`) leaves half a message in
    the pool's pipe, and concurrent.futures' exit hook would wait for the rest forever."""
    workers = sys.modules.get("kbt.workers")
    if workers is not None and workers.stopped_mid_task:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="kbt")
def main() -> None:
    """Design, evolve, analyse and deploy behaviour trees for kilobot swarms.

    Tree files use the paper's notation, e.g. seqm2(ifge(0, detected_food), mf()).
    FILE arguments accept '-' for standard input. Exit codes: 0 success,
    1 a check failed, 2 bad input (file:line:col: message), 130 interrupted.
    """

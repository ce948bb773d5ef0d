"""The click group of the kbt command line (`kbt.cli.main`): commands loaded when used."""

from __future__ import annotations

import importlib
import importlib.util

import click

from kbt import __version__

from . import COMMANDS, SUMMARIES
from .process import ERRORS, own_process, report


def _echo(message: str) -> None:
    click.echo(message, err=True)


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
        with own_process(_echo):
            return super().main(*args, **kwargs)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ERRORS as err:
            ctx.exit(report(err, _echo))


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="kbt")
def main() -> None:
    """Design, evolve, analyse and deploy behaviour trees for kilobot swarms.

    Tree files use the paper's notation, e.g. seqm2(ifge(0, detected_food), mf()).
    FILE arguments accept '-' for standard input. Exit codes: 0 success,
    1 a check failed, 2 bad input (file:line:col: message), 130 interrupted.
    """

"""Options and helpers shared by the commands."""

from __future__ import annotations

import json
import sys
from typing import Any

import click

tree_file = click.argument("file", metavar="FILE|-", type=str)
tree_files = click.argument("files", metavar="FILE...|-", type=str, nargs=-1, required=True)
json_option = click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON on stdout.")


def print_json(data: Any) -> None:
    json.dump(data, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")


def stderr_console():
    from rich.console import Console

    return Console(stderr=True)


def stdout_console():
    from rich.console import Console

    return Console()


def warn_not_simulated(world, controller: str = "model") -> None:
    """Say on stderr which of the world's parameters this engine does not model yet (they are ignored)."""
    from kbt.sim.presets import not_simulated

    missing = not_simulated(world, controller)
    if missing:
        what = "--controller firmware" if controller == "firmware" else f'physics = "{world.physics}"'
        click.echo(f"kbt: note: {what} does not model {', '.join(missing)}; "
                   "they are ignored (benchmarks/KILOBOX.md)", err=True)

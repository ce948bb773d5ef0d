"""Options and helpers shared by the commands."""

from __future__ import annotations

import math
import sys
from typing import Any

import click

tree_file = click.argument("file", metavar="FILE|-", type=str)
tree_files = click.argument("files", metavar="FILE...|-", type=str, nargs=-1, required=True)
json_option = click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON on stdout.")


class FiniteFloat(click.FloatRange):
    """A float option (with optional bounds, as click.FloatRange) that refuses nan and inf.

    click's FloatRange lets nan through every bound (comparisons with nan are false)."""

    name = "finite float"

    def convert(self, value, param, ctx):
        value = super().convert(value, param, ctx)
        if not math.isfinite(value):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return value


def json_safe(data: Any) -> Any:
    """`data` with every nan/inf float replaced by None (JSON has no such numbers)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: json_safe(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [json_safe(v) for v in data]
    return data


def print_json(data: Any) -> None:
    """`data` as strict JSON on stdout (a non-finite number is printed as null, never NaN/Infinity)."""
    import json

    json.dump(json_safe(data), sys.stdout, indent=2, sort_keys=False, allow_nan=False)
    sys.stdout.write("\n")


def stderr_console():
    from rich.console import Console

    return Console(stderr=True)


def stdout_console():
    """A rich console on stdout; a reader that went away (`kbt show x | head`) ends the command quietly."""
    from rich.console import Console

    class _PipeConsole(Console):
        def on_broken_pipe(self) -> None:
            # rich exits 1 here; a closed pipeline is not an error, so let kbt's one handler take it (exit 0).
            self.quiet = True
            raise BrokenPipeError

    return _PipeConsole()


def warn_not_simulated(world, controller: str = "model") -> None:
    """Say on stderr which of the world's parameters this engine does not model yet (they are ignored)."""
    from kbt.sim.presets import not_simulated

    missing = not_simulated(world, controller)
    if missing:
        what = "--controller firmware" if controller == "firmware" else f'physics = "{world.physics}"'
        click.echo(f"kbt: note: {what} does not model {', '.join(missing)}; "
                   "they are ignored (benchmarks/KILOBOX.md)", err=True)

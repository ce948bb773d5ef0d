"""What commands print, without click: JSON on stdout, rich consoles, notes on stderr."""

from __future__ import annotations

import math
import sys

TYPE_CHECKING = False  # (typing is 4 ms of a plain `kbt sim`'s start-up: annotations only)
if TYPE_CHECKING:
    from typing import Any

from .process import say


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
    from kbt.sim.world import not_simulated

    missing = not_simulated(world, controller)
    if missing:
        what = "--controller firmware" if controller == "firmware" else f'physics = "{world.physics}"'
        say(f"kbt: note: {what} does not model {', '.join(missing)}; they are ignored (benchmarks/KILOBOX.md)")

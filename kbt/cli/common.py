"""Options and helpers shared by the commands."""

from __future__ import annotations

import math

import click

from .output import json_safe, print_json, stderr_console, stdout_console, warn_not_simulated

__all__ = ["FiniteFloat", "json_option", "json_safe", "print_json", "stderr_console", "stdout_console", "tree_file",
           "tree_files", "warn_not_simulated"]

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

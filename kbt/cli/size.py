"""kbt size: the trees' resources on the kilobot, as a CI check."""

from __future__ import annotations

import sys

import click

from kbt.errors import KbtError, UsageError
from kbt.io import read_tree
from kbt.resources import (
    DERATE_FROM,
    RUNTIME_MEASURED_WITH,
    RUNTIME_STACK_PER_LEVEL,
    STACK_BUDGET,
    STACK_PER_LEVEL,
    TREE_BUDGET,
    Budget,
)
from kbt.size import SizeReport, size_report

from .common import FiniteFloat, json_option, print_json, stdout_console, tree_files


def budget_options(f):
    """--tree-budget, --stack-budget, --stack-per-level (paper defaults); shared with compile."""
    f = click.option("--stack-per-level", type=click.IntRange(min=1), default=STACK_PER_LEVEL,
                     show_default=True, help="Stack bytes one level of tree depth costs.")(f)
    f = click.option("--stack-budget", type=click.IntRange(min=1), default=STACK_BUDGET,
                     show_default=True, help="Stack bytes available to the tree's tick.")(f)
    f = click.option("--tree-budget", type=click.IntRange(min=1), default=TREE_BUDGET,
                     show_default=True, help="RAM bytes available to the tree's image.")(f)
    return f


def make_budget(tree_budget: int, stack_budget: int, stack_per_level: int) -> Budget:
    return Budget(tree_budget, stack_budget, stack_per_level)


@click.command()
@tree_files
@click.option("--max-usage", type=FiniteFloat(min=0, min_open=True), default=DERATE_FROM,
              show_default=True, help="Exit 1 if a tree's r_usage is above this (0.75: fitness not derated).")
@budget_options
@click.option("--top", type=click.IntRange(min=0), default=3, show_default=True,
              help="How many of the largest subtrees to list.")
@json_option
def size(files: tuple[str, ...], max_usage: float, tree_budget: int, stack_budget: int,
         stack_per_level: int, top: int, as_json: bool) -> None:
    """Report each tree's bytes, depth, stack and r_usage; exit 1 if any is over --max-usage."""
    if files.count("-") > 1:
        raise UsageError("'-' (stdin) can be given only once")
    budget = make_budget(tree_budget, stack_budget, stack_per_level)
    reports: list[SizeReport] = []
    bad = False
    for path in files:
        try:
            tree = read_tree(path)
        except KbtError as err:  # report every bad file, then exit 2
            click.echo(str(err), err=True)
            bad = True
            continue
        reports.append(size_report(tree, "<stdin>" if path == "-" else path, budget, max_usage, top))
    if as_json:
        print_json([r.as_dict() for r in reports])
    else:
        console = stdout_console()
        for r in reports:
            _print_report(console, r)
        if reports:
            console.print(_budget_line(budget), style="dim", highlight=False)
    over = [r for r in reports if not r.ok]
    for r in over:
        click.echo(f"{r.source}: r_usage {r.resources.r_usage:.3f} is over --max-usage {max_usage:g} "
                   f"({r.binding} budget)", err=True)
    if bad:
        sys.exit(2)
    if over:
        sys.exit(1)


def _budget_line(b: Budget) -> str:
    per_level = f"{b.stack_per_level} bytes a level"
    if b.stack_per_level == STACK_PER_LEVEL:
        per_level += (f" (the paper's figure; kbt's runtime measures {RUNTIME_STACK_PER_LEVEL}, "
                      f"{RUNTIME_MEASURED_WITH})")
    return f"r_usage = max(bytes / {b.tree_bytes}, stack / {b.stack_bytes}); stack = depth x {per_level}"


def _print_report(console, r: SizeReport) -> None:
    from rich.markup import escape
    from rich.table import Table

    res, b = r.resources, r.budget
    verdict = "[green]ok[/]" if r.ok else "[bold red]OVER[/]"
    cmp = "<=" if r.ok else ">"
    console.print(f"[bold]{escape(r.source)}[/]: {verdict}, r_usage {res.r_usage:.3f} {cmp} {r.max_usage:g} "
                  f"({r.binding} budget binds)", highlight=False)
    table = Table(show_edge=False, pad_edge=False)
    for col in ("nodes", "bytes", "depth", "stack", "r_usage", "k"):
        table.add_column(col, justify="right", no_wrap=True)
    table.add_row(str(res.nodes), f"{res.tr_size} / {b.tree_bytes}", str(res.depth),
                  f"{res.tr_stack} / {b.stack_bytes}", f"{res.r_usage:.3f}", f"{res.k:.3f}")
    console.print(table)
    if r.largest:
        heads = ("largest subtrees", "node", "nodes", "bytes", "share")
        rows = [(f"at {s.where}", s.name, str(s.nodes), str(s.bytes), f"{s.share:.0%}") for s in r.largest]
        widths = [max(len(h), *(len(row[j]) for row in rows)) for j, h in enumerate(heads)]
        # The figures stay whole; only the tree text gives way to a narrow terminal.
        room = max(12, console.width - sum(widths) - 2 * len(widths))
        sub = Table(show_edge=False, pad_edge=False, box=None, header_style="dim")
        for j, col in enumerate(heads):
            sub.add_column(col, justify="right" if j >= 2 else "left", no_wrap=True, width=widths[j])
        sub.add_column("tree", no_wrap=True)
        for row, s in zip(rows, r.largest):
            text = s.text if len(s.text) <= room else s.text[: room - 1] + "…"
            sub.add_row(*row, escape(text))
        console.print(sub)
    console.print()

"""kbt report: the paper's Table 4 for evolution run directories."""

from __future__ import annotations

import click

from kbt.errors import UsageError

from .common import json_option, print_json, stdout_console

_HELP = """Table 4 of the paper for evolution runs: one row per lineage, best first.

\b
Per lineage: its best individual's fitness during evolution and the
generation it was found; its re-evaluation over the final runs (mean,
sample sd, standard error of the mean); nodes, bytes and depth before/after
kbt simplify; the blackboard entries (1-9) and node kinds the simplified
tree uses (the paper's X marks).  Runs by kbt evolve re-evaluate every
lineage's best at the end; --reevaluate adds what is missing to an existing
finished run (written to its final.json and checkpoint; interrupted, it
continues where it stopped).

\b
Exit codes: 0 success, 2 bad input, 130/143 interrupted (SIGINT/SIGTERM)
during --reevaluate, with every finished lineage kept.
"""


@click.command(help=_HELP)
@click.argument("run_dirs", metavar="RUN_DIR...", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("--reevaluate", is_flag=True, help="First re-evaluate lineage bests that have no re-evaluation.")
@click.option("--final-runs", type=click.IntRange(min=1, max=10**7), default=None,
              help="Simulations per re-evaluation.  [default: the run's own --final-runs, or 200]")
@click.option("--workers", type=click.IntRange(min=1, max=1024), default=1, show_default=True,
              help="Local worker processes for --reevaluate.")
@click.option("--scheduler", metavar="ADDRESS", default=None, help="Re-evaluate on this Dask scheduler.")
@click.option("--sort", "by", type=click.Choice(["fitness", "mean"]), default="fitness", show_default=True,
              help="Rank by fitness during evolution (the paper's Table 4) or by the re-evaluated mean.")
@click.option("--top", type=click.IntRange(min=1), default=None, help="Only the best N rows.")
@click.option("--markdown", "as_markdown", is_flag=True, help="Print a Markdown table (for papers).")
@json_option
def report(run_dirs: tuple[str, ...], reevaluate: bool, final_runs: int | None, workers: int,
           scheduler: str | None, by: str, top: int | None, as_markdown: bool, as_json: bool) -> None:
    from kbt.evolve import report as rep

    if as_json and as_markdown:
        raise UsageError("--json and --markdown: choose one")
    if (final_runs is not None or workers > 1 or scheduler) and not reevaluate:
        raise UsageError("--final-runs, --workers and --scheduler belong to --reevaluate")
    if scheduler and workers > 1:
        raise UsageError("--workers and --scheduler: choose one (a Dask cluster has its own workers)")
    if len(set(run_dirs)) != len(run_dirs):
        raise UsageError("a RUN_DIR is given twice")
    if reevaluate:
        _reevaluate(run_dirs, final_runs, workers, scheduler, as_json)
    rows = [row for d in run_dirs for row in rep.lineage_rows(d)]
    rows = rep.ranked(rows, by)
    if top:
        rows = rows[:top]
    multi = len(run_dirs) > 1
    if as_json:
        print_json({"rows": rows, "summary": rep.summary(rows)})
        return
    if as_markdown:
        click.echo(rep.markdown(rows, multi), nl=False)
        return
    from rich.table import Table

    cols = rep.table_columns(multi, marks=False)
    table = Table(title="kbt report: lineage bests (Table 4)", caption=rep.LEGEND, caption_justify="left")
    for c in cols:
        table.add_column(c, justify="left" if c in ("run", "entries", "kinds") else "right",
                         no_wrap=c not in ("run", "entries", "kinds"))
    for r in rows:
        table.add_row(*rep.table_cells(r, multi, marks=False))
    console = stdout_console()
    console.print(table)
    s = rep.summary(rows)
    console.print(f"{s['lineages']} lineage(s), {s['reevaluated']} re-evaluated; best re-evaluated "
                  f"{rep._num(s['best_mean'])}, median {rep._num(s['median_mean'])}; "
                  f"{s['simulations']} simulations during evolution", markup=False, highlight=False)


def _reevaluate(run_dirs, final_runs, workers, scheduler, quiet: bool) -> None:
    import json

    from kbt.evolve import make_evaluator
    from kbt.evolve import report as rep
    from kbt.evolve.lock import RunLock
    from kbt.evolve.run import CHECKPOINT
    from kbt.evolve.schema import load_checkpoint

    from .evolve import _Bar, _Stop

    with _Stop() as stop:
        for d in run_dirs:
            with RunLock(d, "kbt report --reevaluate"):
                world = load_checkpoint(__import__("pathlib").Path(d) / CHECKPOINT)["config"]["world"]
                bar = _Bar(quiet)
                bar.begin(1, 0, 1)  # the bar shows "final" and the batches of the lineage in flight
                with make_evaluator(json.dumps(world, sort_keys=True), workers, scheduler) as evaluator:
                    try:
                        n = rep.reevaluate(d, final_runs, evaluator, bar, stop)
                    finally:
                        bar.close()
                if not quiet:
                    click.echo(f"kbt report: {d}: {n} lineage best(s) re-evaluated", err=True)
        stop.finished()

"""kbt sim: simulate a tree in the foraging world and summarise its fitness."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from kbt.errors import UsageError
from kbt.format import format_tree
from kbt.io import read_tree, write_atomic
from kbt.sim.presets import describe_presets

PRESET_HELP = describe_presets()

from .common import json_option, print_json, stderr_console, stdout_console, tree_file, warn_not_simulated


def _write(path: str, data: bytes, what: str) -> None:
    try:
        write_atomic(path, data)
    except OSError as err:
        raise UsageError(f"{path}: cannot write the {what}: {err.strerror or err}") from None


@click.command()
@tree_file
@click.option("--runs", type=click.IntRange(min=1), default=200, show_default=True,
              help="Simulations, runs 0..RUNS-1 (each its own start headings, phases and noise).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Local worker processes (results are identical for any number).")
@click.option("--world", "world_specs", multiple=True, metavar="FILE.toml|PRESET",
              help="World parameters: a TOML file of overrides, or a built-in preset by name; repeat to "
                   "layer them, later ones overriding earlier ones (--world kilobox --world over.toml). "
                   f"Presets: {PRESET_HELP}.  [default: the paper's world]")
@json_option
@click.option("--trails", metavar="FILE.png|.svg", help="Draw run 0's robot paths (the paper's Fig 4).")
@click.option("--record", "record_file", metavar="FILE.npz",
              help="Write every robot's pose, motor and carrying state per control step (columnar .npz).")
def sim(file: str, runs: int, seed: int, workers: int, world_specs: tuple[str, ...], as_json: bool,
        trails: str | None, record_file: str | None) -> None:
    """Simulate a tree over many runs and print its fitness."""
    from kbt.resources import resources
    from kbt.sim.parallel import simulate_many, total_runs
    from kbt.sim.report import summary
    from kbt.sim.world import World

    tree = read_tree(file)
    world = World.resolve(world_specs)
    warn_not_simulated(world)
    if trails:
        from kbt.sim.trails import trails_format

        fmt = trails_format(trails)
    for out in (trails, record_file):
        if out and not Path(out).resolve().parent.is_dir():
            raise UsageError(f"{out}: no such folder to write into")
    def want_record(run: int) -> bool:
        return record_file is not None or (trails is not None and run == 0)  # --trails draws run 0

    # rich only for a terminal: piped runs (--json in pipelines, evolution scripts) start faster without it
    console = stderr_console() if sys.stderr.isatty() else None
    if console is not None and console.is_terminal:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        progress = Progress(TextColumn("simulating"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                            console=console, transient=True)
    else:
        progress = None
    if progress is not None:
        with progress:
            task = progress.add_task("sim", total=total_runs(world, range(runs)))
            results = simulate_many(tree, world, seed, range(runs), workers=workers, record=want_record,
                                    on_batch=lambda rs: progress.advance(task, len(rs)))
    else:
        results = simulate_many(tree, world, seed, range(runs), workers=workers, record=want_record)

    if trails:
        from kbt.sim.trails import draw_trails

        _write(trails, draw_trails(results[0], world, fmt), "trails figure")
    if record_file:
        from kbt.sim.record import record_bytes

        _write(record_file, record_bytes(results, world, seed, format_tree(tree)), "record")

    res = resources(tree)
    report = {"tree": "<stdin>" if file == "-" else file, "runs": runs, "seed": seed, "k": res.k,
              "r_usage": res.r_usage, "food_max": world.food_max} | summary(results)
    if as_json:
        print_json(report)
        return
    _print_table(report)


def _print_table(report: dict) -> None:
    from rich.table import Table

    from kbt.sim.report import STATS

    table = Table(title=f"{report['tree']}: {report['runs']} runs, seed {report['seed']}",
                  caption=f"food = items delivered to the nest; fitness = k x food / food_max, k = {report['k']:.3g} (r_usage "
                          f"{report['r_usage']:.3f}), food_max = {report['food_max']:g}")
    table.add_column("")
    for s in STATS:
        table.add_column(s, justify="right")
    table.add_row("fitness", *(f"{report['fitness'][s]:.4f}" for s in STATS))
    table.add_row("food", *(f"{report['food'][s]:.1f}" for s in STATS))
    table.add_row("pickups", *(f"{report['pickups'][s]:.1f}" for s in STATS))
    stdout_console().print(table)

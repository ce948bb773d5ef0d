"""kbt sim: simulate a tree in the foraging world and summarise its fitness."""

from __future__ import annotations

import click

from kbt.sim.presets import describe_presets

from .common import FiniteFloat, json_option, tree_file
from .simrun import run_sim

PRESET_HELP = describe_presets()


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
@click.option("--animate", metavar="FILE.gif|.mp4",
              help="Animate run 0: robots as discs with heading, coloured by carrying, time and food delivered.")
@click.option("--fps", type=FiniteFloat(min=1, max=60), default=10, show_default=True,
              help="Animation frames per second.")
@click.option("--speed", type=FiniteFloat(min=0, min_open=True),
              help="Animation speed, simulated seconds per second of video [default: a frame every control "
                   "step, fps x 0.5 s]; higher speeds skip control steps.")
@click.option("--coverage", is_flag=True,
              help="Count, per node, ticks and SUCCESS/FAILURE/RUNNING over all runs and robots (replayed "
                   "through the reference interpreter); nodes never ticked are marked.")
@click.option("--controller", type=click.Choice(["model", "firmware"]), default="model", show_default=True,
              help="model: kbt's controller model; firmware: every robot runs the C program of `kbt firmware` "
                   "(host build, needs a C compiler).")
def sim(file: str, runs: int, seed: int, workers: int, world_specs: tuple[str, ...], as_json: bool,
        trails: str | None, record_file: str | None, animate: str | None, fps: float, speed: float | None,
        coverage: bool, controller: str) -> None:
    """Simulate a tree over many runs and print its fitness."""
    run_sim(file, runs, seed, workers, world_specs, as_json, trails, record_file, animate, fps, speed, coverage,
            controller)

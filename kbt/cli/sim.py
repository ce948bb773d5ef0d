"""kbt sim: simulate a tree in the foraging world and summarise its fitness."""

from __future__ import annotations

import sys

import click

from kbt.errors import UsageError
from kbt.format import format_tree
from kbt.io import check_writable, read_tree, write_atomic
from kbt.sim.presets import describe_presets

from .common import (
    FiniteFloat,
    json_option,
    print_json,
    stderr_console,
    stdout_console,
    tree_file,
    warn_not_simulated,
)

PRESET_HELP = describe_presets()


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
    from kbt.resources import resources
    from kbt.sim.parallel import simulate_many, total_runs
    from kbt.sim.report import summary
    from kbt.sim.world import World

    tree = read_tree(file)
    world = World.resolve(world_specs)
    warn_not_simulated(world, controller)
    if trails:
        from kbt.sim.trails import trails_format

        fmt = trails_format(trails)
    if animate:
        from kbt.animate import animation_format, timing

        anim_fmt = animation_format(animate)
        timing(world.tick_steps * world.dt, fps, speed)  # refuse a bad --speed before simulating
    for out in (trails, record_file, animate):  # before simulating: a bad output path is known at once
        if out:
            check_writable(out)
    from kbt.sim.world import check_memory
    from kbt.workers import workers_note

    # --record and --coverage keep every run's trajectory
    check_memory(world, runs, workers, record=record_file is not None or bool(coverage))
    note = workers_note(workers)
    if note:
        click.echo(f"kbt sim: {note}", err=True)

    def want_record(run: int) -> bool:
        # --trails and --animate draw run 0; --coverage replays every run
        return record_file is not None or coverage or ((trails or animate) is not None and run == 0)

    cov = None
    if coverage:
        from kbt.coverage import Coverage

        cov = Coverage.empty(tree)

    def count(batch_results) -> None:
        if cov is not None:
            from kbt.trace import ReplayError

            try:
                for r in batch_results:
                    if r.run < runs:
                        cov.add_run(r)
            except ReplayError as err:
                raise UsageError(f"--coverage: {err}") from None

    if controller == "firmware":
        for flag, given in (("--trails", trails), ("--record", record_file), ("--animate", animate),
                            ("--coverage", coverage)):
            if given:
                raise UsageError(f"{flag}: not available with --controller firmware (it records no trajectories)")
    if controller == "firmware":
        from kbt.firmware.sim import simulate_firmware

        simulate_many = simulate_firmware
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
                                    on_batch=lambda rs: (count(rs), progress.advance(task, len(rs))))
    else:
        results = simulate_many(tree, world, seed, range(runs), workers=workers, record=want_record,
                                on_batch=count if cov is not None else None)

    if trails:
        from kbt.sim.trails import draw_trails

        _write(trails, draw_trails(results[0], world, fmt), "trails figure")
    if animate:
        from kbt.animate import animation_bytes

        _write(animate, animation_bytes(results[0], world, anim_fmt, fps=fps, speed=speed), "animation")
    if record_file:
        from kbt.sim.record import record_bytes

        _write(record_file, record_bytes(results, world, seed, format_tree(tree)), "record")

    res = resources(tree)
    report = {"tree": "<stdin>" if file == "-" else file, "controller": controller, "runs": runs, "seed": seed,
              "k": res.k,
              "r_usage": res.r_usage, "food_max": world.food_max} | summary(results)
    if cov is not None:
        report["coverage"] = cov.to_json()
    if as_json:
        print_json(report)
        return
    _print_table(report)
    if cov is not None:
        from kbt.show import rich_tree

        c = report["coverage"]
        stdout_console().print(f"coverage: {c['robot_ticks']:,} robot ticks ({c['runs']} runs x {c['robots']} robots); "
                               f"{c['never_ticked']} of {len(c['nodes'])} nodes never ticked")
        stdout_console().print(rich_tree(tree, cov.notes(), missing="[bold red]never ticked[/]"))


def _print_table(report: dict) -> None:
    from kbt.sim.report import STATS

    from .table import console_width, plain_stdout, render

    title = f"{report['tree']}: {report['runs']} runs, seed {report['seed']}"
    caption = (f"food = items delivered to the nest; fitness = k x food / food_max, k = {report['k']:.3g} (r_usage "
               f"{report['r_usage']:.3f}), food_max = {report['food_max']:g}")
    rows = [["fitness", *(f"{report['fitness'][s]:.4f}" for s in STATS)],
            ["food", *(f"{report['food'][s]:.1f}" for s in STATS)],
            ["pickups", *(f"{report['pickups'][s]:.1f}" for s in STATS)]]
    # rich's own lines without importing rich, whenever it would print plain text (pipes, files, scripts)
    text = render(title, caption, ["", *STATS], [False, *(True for _ in STATS)], rows, console_width()) \
        if plain_stdout() else None
    if text is not None:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    from rich.table import Table
    from rich.text import Text

    # (Text: a file name is printed as it is, not read as markup: `[x].bt` lost its brackets, `a[/]b.bt` crashed)
    table = Table(title=Text(title, style="table.title"), caption=Text(caption, style="table.caption"))
    table.add_column("")
    for s in STATS:
        table.add_column(s, justify="right")
    for r in rows:
        table.add_row(*r)
    stdout_console().print(table)

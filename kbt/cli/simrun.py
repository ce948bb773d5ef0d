"""kbt sim's work, without click; and the arguments it reads itself, so that a plain `kbt sim` loads no click.

`kbt.cli.sim` is the click command (its options, help and errors); it calls `run_sim`.  `kbt.cli.run`
first asks `fast_arguments` whether it understands the command line: a tree file (or '-') and the
options in FAST_OPTIONS, each value plainly valid.  Anything else (help, a bad or unusual value, any
other option, an option twice) is left to click, so every message and help text stays click's; what
is taken here runs as click would run it (tests/test_sim_fast.py compares the two paths' outputs and
exit codes, and FAST_OPTIONS with the click command's options).
"""

from __future__ import annotations

import sys

# Every parameter of `kbt sim` and its default (the click command's defaults: the test holds them together).
DEFAULTS = {"runs": 200, "seed": 0, "workers": 1, "world_specs": (), "as_json": False, "trails": None,
            "record_file": None, "animate": None, "fps": 10, "speed": None, "coverage": False,
            "controller": "model"}
# option -> (parameter, kind): an integer of at least this, a flag, or a value that may repeat
FAST_OPTIONS = {"--runs": ("runs", 1), "--seed": ("seed", 0), "--workers": ("workers", 1),
                "--world": ("world_specs", "multiple"), "--json": ("as_json", "flag")}
_MAX_DIGITS = 18  # longer numbers are click's to read (and to refuse)


def fast_arguments(argv: list[str]) -> dict | None:
    """run_sim's arguments for `kbt ARGV`, or None if ARGV is not a plain `kbt sim` this module reads itself."""
    if not argv or argv[0] != "sim":
        return None
    args = dict(DEFAULTS)
    seen: set[str] = set()
    file = None
    tokens = iter(argv[1:])
    for token in tokens:
        if "\x1b" in token:  # (a style code: click's messages would strip it)
            return None
        if token == "-" or (token and not token.startswith("-")):
            if file is not None:
                return None
            file = token
            continue
        name, eq, value = token.partition("=")
        spec = FAST_OPTIONS.get(name)
        if spec is None or (name in seen and spec[1] != "multiple"):
            return None
        seen.add(name)
        param, kind = spec
        if kind == "flag":
            if eq:
                return None
            args[param] = True
            continue
        if not eq:
            value = next(tokens, None)
            if value is None:
                return None
        if not value or value.startswith("-") or "\x1b" in value:
            return None
        if kind == "multiple":
            args[param] = (*args[param], value)
            continue
        if not (value.isascii() and value.isdigit() and len(value) <= _MAX_DIGITS) or int(value) < kind:
            return None
        args[param] = int(value)
    if file is None:
        return None
    args["file"] = file
    return args


def run_fast(arguments: dict) -> None:
    """`kbt sim` of `fast_arguments`' reading, as a process: its streams, its errors, its exit code."""
    import gc

    from .process import ERRORS, own_process, report

    # No cyclic garbage collection while kbt's modules load and the run is set up (7 collections, 1 ms of a
    # plain `kbt sim`): what loading makes stays, and run_sim moves it out of the collector's sight
    # (gc.freeze) before turning collection back on to simulate.
    gc.disable()
    try:
        with own_process():
            try:
                run_sim(**arguments)
            except ERRORS as err:
                sys.exit(report(err))
    finally:
        gc.enable()
    _exit_done()


def _exit_done() -> None:
    """Exit 0 once `kbt sim` is done (its output flushed by own_process), skipping the interpreter's teardown
    when nothing is left to tear down: no worker pool, no other thread.  Tearing down every module and
    object costs about 10 ms, a third of a plain `kbt sim`'s own start-up; it writes nothing of ours."""
    import os

    threading = sys.modules.get("threading")  # (not imported: no thread was started by it)
    if (threading is None or threading.active_count() == 1) and "multiprocessing" not in sys.modules \
            and "concurrent.futures" not in sys.modules:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()  # (nothing is left in stdout: own_process flushed it, and said if it failed)
            except (AttributeError, OSError, ValueError):
                pass
        os._exit(0)
    sys.exit(0)


def _write(path: str, data: bytes, what: str) -> None:
    from kbt.errors import UsageError
    from kbt.io import write_atomic

    try:
        write_atomic(path, data)
    except OSError as err:
        raise UsageError(f"{path}: cannot write the {what}: {err.strerror or err}") from None


def run_sim(file: str, runs: int, seed: int, workers: int, world_specs: tuple[str, ...], as_json: bool,
            trails: str | None, record_file: str | None, animate: str | None, fps: float, speed: float | None,
            coverage: bool, controller: str) -> None:
    """Simulate the tree in `file` and print its summary (the parameters are kbt sim's options)."""
    from kbt.errors import UsageError
    from kbt.io import check_writable, read_tree
    from kbt.resources import resources
    from kbt.sim.parallel import simulate_many, total_runs
    from kbt.sim.report import summary
    from kbt.sim.world import World

    from .output import print_json, stderr_console, stdout_console, warn_not_simulated
    from .process import say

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

    # --record and --coverage keep every run's trajectory
    check_memory(world, runs, workers, record=record_file is not None or bool(coverage))
    if workers > 1:  # (one worker fits any machine)
        from kbt.workers import workers_note

        note = workers_note(workers)
        if note:
            say(f"kbt sim: {note}")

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
    import gc

    if not gc.isenabled():  # (run_fast's start-up is over: its objects stay, none is collected again)
        gc.freeze()
        gc.enable()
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
        from kbt.format import format_tree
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

    from .output import stdout_console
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

"""kbt trace: one robot's tree, tick by tick."""

from __future__ import annotations

import re
import sys

import click

from kbt.errors import UsageError

from .common import json_option, stdout_console, tree_file

MOTOR_NAMES = {0: "off", 1: "left", 2: "right", 3: "forward"}


def _ticks_range(value: str | None) -> tuple[int, int | None]:
    if value is None:
        return 0, None
    m = re.fullmatch(r"\s*(\d*)\s*:\s*(\d*)\s*", value) or re.fullmatch(r"\s*(\d+)\s*", value)
    if not m:
        raise UsageError(f"--ticks {value!r}: expected START:END (either may be omitted) or one tick")
    if len(m.groups()) == 1:
        t = int(m.group(1))
        return t, t + 1
    return int(m.group(1) or 0), (int(m.group(2)) if m.group(2) else None)


@click.command()
@tree_file
@click.option("--inputs", "inputs_file", metavar="FILE.csv|-",
              help="Sensor entries per tick: a header naming entries 3..9 (e.g. detected_food,density), "
                   "optionally a tick column; one row a tick; entries not given are 0.")
@click.option("--run", "run", type=click.IntRange(min=0), help="Replay a robot of this simulation run instead.")
@click.option("--robot", type=click.IntRange(min=0), default=0, show_default=True, help="The robot, with --run.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Simulation seed with --run; with --inputs, the seed of probm's draws.")
@click.option("--world", "world_file", metavar="FILE.toml", help="World parameters, with --run (as kbt sim).")
@click.option("--ticks", "ticks", metavar="START:END",
              help="Show only these ticks (END excluded; the CSV's tick numbers if it has them), or one tick.")
@json_option
@click.option("--btlog", metavar="FILE.btlog", help="Also write the trace as a Groot2 log (replay it in Groot2).")
def trace(file: str, inputs_file: str | None, run: int | None, robot: int, seed: int, world_file: str | None,
          ticks: str | None, as_json: bool, btlog: str | None) -> None:
    """Show which nodes a tree ticked each tick, what each returned, the blackboard and motors.

    Inputs come from a CSV (--inputs) or from one robot of a simulation
    (--run R --robot K, replayed exactly through the reference interpreter).
    --json prints JSON lines (format kbt-trace-1: a header line naming the
    nodes, then one line a tick); `kbt show TREE --status TRACE.jsonl --tick N`
    draws one of its ticks again.
    """
    from kbt.io import read_text, read_tree, write_atomic
    from kbt.trace import btlog_bytes, jsonl_lines, read_inputs_csv, seeded_draw, trace_inputs

    if (inputs_file is None) == (run is None):
        raise UsageError("give either --inputs FILE.csv or --run R (with --robot K)")
    if inputs_file == "-" and file == "-":
        raise UsageError("the tree and --inputs cannot both be '-' (stdin)")
    tree = read_tree(file)
    start, end = _ticks_range(ticks)
    if inputs_file is not None:
        if world_file is not None:
            raise UsageError("--world is for --run; with --inputs the CSV gives the sensors")
        source, text = read_text(inputs_file)
        inputs, labels = read_inputs_csv(text, source)
        records = list(trace_inputs(tree, inputs, seeded_draw(seed), labels))
        about = {"inputs": source, "seed": seed}
    else:
        records = _replay_run(tree, run, robot, seed, world_file)
        about = {"run": run, "robot": robot, "seed": seed}
    if btlog:
        write_atomic(btlog, btlog_bytes(tree, records))
    shown = [r for r in records if start <= (r.tick if r.label is None else r.label) and
             (end is None or (r.tick if r.label is None else r.label) < end)]
    if as_json:
        for line in jsonl_lines(tree, shown, about):
            sys.stdout.write(line + "\n")
        return
    console = stdout_console()
    for rec in shown:
        console.print(_tick_view(tree, rec))


def _replay_run(tree, run: int, robot: int, seed: int, world_file: str | None):
    from kbt.sim import World, simulate
    from kbt.trace import ReplayError, replay, valid_ticks

    world = World.load(world_file) if world_file else World()
    if robot >= world.n_robots:
        raise UsageError(f"--robot {robot}: the world has {world.n_robots} robots (0..{world.n_robots - 1})")
    (res,) = simulate(tree, world, seed, [run], record=True)
    t = res.trajectory
    if getattr(t, "blackboard", None) is None or getattr(t, "draws", None) is None:
        raise UsageError("--run needs a simulator that records blackboards and draws (Trajectory.blackboard); "
                         "this kbt's does not yet: use --inputs")
    ok = valid_ticks(t.time[:, robot])
    try:
        return list(replay(tree, t.blackboard[ok, robot], t.draws[ok, robot], t.motor[ok, robot]))
    except ReplayError as err:
        raise UsageError(f"run {run}, robot {robot}: replay diverged from the simulation: {err}") from None


def _tick_view(tree, rec):
    from rich.console import Group
    from rich.padding import Padding
    from rich.text import Text

    from kbt.format import format_number
    from kbt.nodes import ENTRIES, SENSOR_ENTRIES
    from kbt.show import rich_tree, status_note
    from kbt.trace import NOT_TICKED

    tick = rec.tick if rec.label is None else rec.label
    head = Text.from_markup(f"[bold]tick {tick}[/]  root {status_note(int(rec.status))}  "
                            f"motors [bold]{MOTOR_NAMES.get(rec.motors, rec.motors)}[/]")
    sensed = "  ".join(f"{ENTRIES[i].name}={format_number(rec.before[i])}" for i in SENSOR_ENTRIES)
    wrote = []
    for i in (1, 2):
        a, b = rec.before[i], rec.after[i]
        wrote.append(f"{ENTRIES[i].name} {format_number(a)}" + (f" -> {format_number(b)}" if a != b else ""))
    notes = [status_note(s) if s != NOT_TICKED else None for s in rec.nodes]
    return Group(head, Padding(Text(f"sensed: {sensed}", style="dim"), (0, 0, 0, 2)),
                 Padding(Text(f"memory: {'  '.join(wrote)}", style="dim"), (0, 0, 0, 2)),
                 rich_tree(tree, notes, prune=True), Text(""))

"""Tick-by-tick traces of one robot's tree: which nodes ran, what each returned.

A trace is the reference interpreter (kbt.interp) watched from outside:
`TracingInterpreter` records, for every tick, each node it entered and the
status it returned, in execution order.  Inputs come from a table of sensor
values (`read_inputs_csv`) or from a recorded simulation (`replay`: the
blackboard each tick started from and its probm draws, so the replay is the
simulated robot's ticks exactly).

Outputs: `TickRecord`s, JSON lines (`jsonl_lines`, format `kbt-trace-1`) and
Groot2 log files (`btlog_bytes`, BehaviorTree.CPP 4's FileLogger2 layout).
"""

from __future__ import annotations

import csv
import difflib
import io
import json
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import Problem, TreeError
from .format import format_tree
from .interp import Draw, Interpreter
from .nodes import ENTRIES, ENTRY_BY_NAME, MOTORS, N_ENTRIES, SENSOR_ENTRIES, Node, Prob, Repeat, Status, f32
from .show import label

TRACE_FORMAT = "kbt-trace-1"
STATUS_NAMES = {Status.SUCCESS: "SUCCESS", Status.FAILURE: "FAILURE", Status.RUNNING: "RUNNING"}
STATUS_BY_NAME = {v: k for k, v in STATUS_NAMES.items()}
NOT_TICKED = -1


class TracingInterpreter(Interpreter):
    """The reference interpreter, recording (node id, status) as each node returns.

    `events` collects ("enter", id) and ("exit", id, status) for the current
    tick, in the order they happen; `counts`, if given, an (n_nodes, 3) int
    array, accumulates each node's results over all ticks (columns SUCCESS,
    FAILURE, RUNNING).
    """

    def __init__(self, tree: Node, events: bool = True, counts: np.ndarray | None = None):
        super().__init__(tree)
        self.record_events = events
        self.events: list[tuple] = []
        self.counts = counts

    def tick(self, bb: list[float], draw: Draw) -> Status:
        self.events = []
        return super().tick(bb, draw)

    def _tick(self, i: int, bb: list[float], draw: Draw) -> Status:
        if self.record_events:
            self.events.append(("enter", i))
        s = super()._tick(i, bb, draw)
        if self.record_events:
            self.events.append(("exit", i, s))
        if self.counts is not None:
            self.counts[i, s] += 1
        return s


@dataclass(frozen=True)
class TickRecord:
    tick: int
    status: Status  # the root's
    before: tuple[float, ...]  # the blackboard the tree saw (motors zeroed)
    after: tuple[float, ...]
    nodes: tuple[int, ...]  # per pre-order node: its status this tick, or NOT_TICKED
    events: tuple[tuple, ...]  # ("enter", id) / ("exit", id, status), in order
    label: int | None = None  # the CSV's tick column, if it had one

    @property
    def motors(self) -> int:
        return int(self.after[MOTORS])


def _record(t: int, interp: TracingInterpreter, before: list[float], status: Status, after: list[float],
            label_: int | None = None) -> TickRecord:
    nodes = [NOT_TICKED] * len(interp.nodes)
    for ev in interp.events:
        if ev[0] == "exit":
            nodes[ev[1]] = int(ev[2])
    return TickRecord(t, status, tuple(before), tuple(after), tuple(nodes), tuple(interp.events), label_)


def seeded_draw(seed: int) -> Callable[[int, int], float]:
    """probm draws for traces from a table: a function of (seed, tick, stream) only."""
    def draw(tick: int, key: int) -> float:
        return float(np.random.default_rng([seed, tick, key]).random(dtype=np.float32))
    return draw


def trace_inputs(tree: Node, inputs: np.ndarray, draw: Callable[[int, int], float],
                 labels: Sequence[int] | None = None) -> Iterator[TickRecord]:
    """Tick `tree` over sensor inputs (ticks, 7) for entries 3..9, as kbt.interp.run_trace does."""
    interp = TracingInterpreter(tree)
    bb = [0.0] * N_ENTRIES
    for t, row in enumerate(np.asarray(inputs, dtype=np.float32)):
        bb[3:] = [float(v) for v in row]
        bb[MOTORS] = 0.0
        before = list(bb)
        status = interp.tick(bb, lambda key, t=t: draw(t, key))
        yield _record(t, interp, before, status, bb, labels[t] if labels is not None else None)


class ReplayError(RuntimeError):
    """The interpreter did not reproduce a recorded tick (simulator and interpreter disagree)."""


def valid_ticks(time: np.ndarray) -> np.ndarray:
    """Rows of a Trajectory that are real ticks: tick 0, and later rows with a time (padding is zero)."""
    ok = time != 0
    ok[0] = True
    return ok


def replay(tree: Node, blackboard: np.ndarray, draws: np.ndarray, motor: np.ndarray | None = None, *,
           events: bool = True, counts: np.ndarray | None = None) -> Iterator[TickRecord]:
    """Replay one robot's recorded ticks through the interpreter.

    `blackboard` (ticks, 10) is what the tree saw at the start of each tick,
    `draws` (ticks, n_keys) its probm draws (Trajectory.blackboard[:, k] and
    .draws[:, k]).  With `motor`, each tick's motors are checked against the
    recording and a ReplayError names the first tick that differs.
    """
    interp = TracingInterpreter(tree, events=events, counts=counts)
    n_keys = draws.shape[1] if draws.ndim == 2 else 0
    for t in range(len(blackboard)):
        bb = [float(v) for v in blackboard[t]]
        bb[MOTORS] = 0.0
        before = list(bb)
        row = draws[t] if n_keys else None

        def draw(key: int, row=row, t=t) -> float:
            if row is None or key >= n_keys:
                raise ReplayError(f"tick {t}: no recorded draw for probm stream {key}")
            return float(row[key])

        status = interp.tick(bb, draw)
        if motor is not None and int(bb[MOTORS]) != int(motor[t]):
            raise ReplayError(f"tick {t}: the interpreter chose motor {int(bb[MOTORS])}, "
                              f"the simulation recorded {int(motor[t])}")
        if t + 1 < len(blackboard):
            for e in (1, 2):  # what the tree wrote must be what the next tick saw
                if np.float32(bb[e]) != blackboard[t + 1][e]:
                    raise ReplayError(f"tick {t}: {ENTRIES[e].name} is {bb[e]} after the tick, "
                                      f"the next tick saw {float(blackboard[t + 1][e])}")
        yield _record(t, interp, before, status, bb)


# --------------------------------------------------------------------------
# Inputs from CSV


def read_inputs_csv(text: str, source: str) -> tuple[np.ndarray, list[int] | None]:
    """Sensor inputs (ticks, 7) and the tick labels (or None) from a CSV text.

    The header names entries 3..9 by name (any order, any subset; others are
    0) and optionally a `tick` column of increasing whole numbers.
    """
    rows = list(csv.reader(io.StringIO(text)))
    line_of = _line_numbers(text)
    while rows and not any(c.strip() for c in rows[0]):
        rows.pop(0)
        line_of.pop(0)
    if not rows:
        raise TreeError(source, text, [Problem(1, 1, "empty CSV: expected a header naming sensor entries, "
                                                     "e.g. detected_food,density")])
    header = [h.strip() for h in rows[0]]
    problems: list[Problem] = []
    cols: dict[int, int] = {}
    tick_col = None
    sensors = {ENTRIES[i].name for i in SENSOR_ENTRIES}
    offset = 1
    for j, name in enumerate(header):
        col = offset
        offset += len(rows[0][j]) + 1
        if name == "tick":
            tick_col = j
            continue
        idx = ENTRY_BY_NAME.get(name)
        if idx is None or idx not in SENSOR_ENTRIES:
            why = (f"{name!r} is written by the tree, not sensed" if idx is not None else
                   f"unknown column {name!r}" + _suggest(name, sorted(sensors | {"tick"})))
            problems.append(Problem(line_of[0], col, f"{why}; columns are tick and the sensor entries "
                                                     f"{', '.join(ENTRIES[i].name for i in SENSOR_ENTRIES)}"))
        elif idx in cols.values():
            problems.append(Problem(line_of[0], col, f"column {name!r} given twice"))
        else:
            cols[j] = idx
    if problems:
        raise TreeError(source, text, problems)
    data = []
    labels: list[int] = []
    for r, row in enumerate(rows[1:], start=1):
        if not any(c.strip() for c in row):
            continue
        line = line_of[r]
        if len(row) != len(header):
            problems.append(Problem(line, 1, f"{len(row)} values, the header has {len(header)} columns"))
            continue
        values = [0.0] * 7
        offset = 1
        for j, cell in enumerate(row):
            col = offset
            offset += len(cell) + 1
            s = cell.strip()
            if j == tick_col:
                if not s.lstrip("-").isdigit():
                    problems.append(Problem(line, col, f"tick {s!r} is not a whole number"))
                elif labels and int(s) <= labels[-1]:
                    problems.append(Problem(line, col, f"tick {s} does not follow tick {labels[-1]}"))
                else:
                    labels.append(int(s))
                continue
            try:
                v = float(s)
            except ValueError:
                problems.append(Problem(line, col, f"{header[j]}: {s!r} is not a number"))
                continue
            if not np.isfinite(f32(v)):
                problems.append(Problem(line, col, f"{header[j]}: {s!r} is not a finite single-precision number"))
                continue
            values[cols[j] - 3] = f32(v)
        data.append(values)
    if problems:
        raise TreeError(source, text, problems)
    if not data:
        raise TreeError(source, text, [Problem(line_of[0], 1, "no rows after the header: one row a tick")])
    return np.array(data, dtype=np.float32), (labels if tick_col is not None else None)


def _line_numbers(text: str) -> list[int]:
    """The line on which each CSV record starts (records may span lines in quotes; ours do not)."""
    return [i + 1 for i, _ in enumerate(text.splitlines())]


def _suggest(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# --------------------------------------------------------------------------
# JSON lines


def _board(values: Sequence[float]) -> dict[str, float]:
    return {e.name: float(np.float32(v)) for e, v in zip(ENTRIES, values, strict=True)}


def header_obj(tree: Node, source: dict | None = None) -> dict:
    nodes = []
    interp = Interpreter(tree)
    parents = [-1] * len(interp.nodes)
    for i, kids in enumerate(interp._kids):
        for k in kids:
            parents[k] = i
    for i, n in enumerate(interp.nodes):
        nodes.append({"id": i, "parent": parents[i], "label": label(n)})
    return {"format": TRACE_FORMAT, "tree": format_tree(tree, compact=True).strip(), "nodes": nodes} | (source or {})


def tick_obj(rec: TickRecord) -> dict:
    out = {"tick": rec.tick if rec.label is None else rec.label, "status": STATUS_NAMES[rec.status],
           "motors": rec.motors, "before": _board(rec.before), "after": _board(rec.after),
           "nodes": [[i, STATUS_NAMES[Status(s)]] for i, s in enumerate(rec.nodes) if s != NOT_TICKED]}
    return out


def jsonl_lines(tree: Node, records: Sequence[TickRecord], source: dict | None = None) -> Iterator[str]:
    yield json.dumps(header_obj(tree, source))
    for rec in records:
        yield json.dumps(tick_obj(rec))


# --------------------------------------------------------------------------
# Groot2 log files

BTLOG_MAGIC = b"BTCPP4-FileLogger2"
IDLE, RUNNING_CODE, SUCCESS_CODE, FAILURE_CODE = 0, 1, 2, 3
BTCPP_CODE = {Status.RUNNING: RUNNING_CODE, Status.SUCCESS: SUCCESS_CODE, Status.FAILURE: FAILURE_CODE}
TICK_US = 500_000  # the kilobot's control step, 2 Hz
START_US = 1_451_606_400_000_000  # 2016-01-01T00:00:00Z: a fixed start keeps files reproducible


def btcpp_transitions(tree: Node, records: Sequence[TickRecord]) -> Iterator[tuple[int, int, int]]:
    """(tick, uid, status code) for every status change BehaviorTree.CPP would make running `tree`.

    BT.CPP keeps a status per node: a control or decorator turns RUNNING when
    ticked; a leaf takes the status it returns; a completed child keeps its
    status until its parent completes and resets its children to IDLE
    (KbtRepeat and KbtProbm reset a child as soon as it completes), and the
    root returns to IDLE after completing.  uids are pre-order from 1.
    """
    interp = Interpreter(tree)
    kids, nodes = interp._kids, interp.nodes
    status = [IDLE] * len(nodes)

    def set_status(t: int, i: int, code: int):
        if status[i] != code:
            status[i] = code
            yield (t, i + 1, code)

    for rec in records:
        t = rec.tick
        for ev in rec.events:
            i = ev[1]
            if ev[0] == "enter":
                if kids[i]:
                    yield from set_status(t, i, RUNNING_CODE)
                continue
            code = BTCPP_CODE[Status(ev[2])]
            if kids[i]:
                per_child = isinstance(nodes[i], Repeat | Prob)
                if code != RUNNING_CODE or per_child:
                    for c in kids[i]:
                        if status[c] != RUNNING_CODE:
                            yield from set_status(t, c, IDLE)
            yield from set_status(t, i, code)
        if status[0] in (SUCCESS_CODE, FAILURE_CODE):
            yield from set_status(t, 0, IDLE)


def btlog_bytes(tree: Node, records: Sequence[TickRecord], start_us: int = START_US) -> bytes:
    """A Groot2 log (.btlog) of the trace, laid out as BT.CPP 4's FileLogger2 writes it."""
    from .convert import to_btcpp

    xml = to_btcpp(tree, uids=True).encode("utf-8")
    out = bytearray(BTLOG_MAGIC + b"\x01" + struct.pack("<i", len(xml)) + xml + struct.pack("<q", start_us))
    last_tick, step = None, 0
    for t, uid, code in btcpp_transitions(tree, records):
        step = step + 1 if t == last_tick else 1
        last_tick = t
        offset = t * TICK_US + step  # one microsecond apart within a tick, in order
        out += offset.to_bytes(6, "little") + struct.pack("<HB", uid, code)
    return bytes(out)


@dataclass(frozen=True)
class Btlog:
    xml: str
    start_us: int
    records: list[tuple[int, int, int]]  # (offset us, uid, status)


def read_btlog(data: bytes) -> Btlog:
    if not data.startswith(BTLOG_MAGIC + b"\x01"):
        raise ValueError("not a BT.CPP 4 FileLogger2 file")
    p = len(BTLOG_MAGIC) + 1
    (n,) = struct.unpack_from("<i", data, p)
    p += 4
    xml = data[p : p + n].decode("utf-8")
    p += n
    (start,) = struct.unpack_from("<q", data, p)
    p += 8
    body = data[p:]
    if len(body) % 9:
        raise ValueError(f"{len(body)} bytes of records is not a whole number of 9-byte records")
    recs = [(int.from_bytes(body[k : k + 6], "little"), *struct.unpack_from("<HB", body, k + 6))
            for k in range(0, len(body), 9)]
    return Btlog(xml, start, recs)

"""The three evaluators of kbt/evolve/evaluate.py, in this process, so mutation testing sees them.

- `Evaluator` (this process), `PoolEvaluator` (real spawned worker processes:
  the submitting side runs here) and `DaskEvaluator` (a real
  dask.distributed scheduler and worker, in this process) give the same
  results, in task order, for any tasks; each reports progress and stops
  soon after `should_stop()` turns true, with nothing left queued;
- `make_evaluator`'s choice from the options, `check_scheduler_address`'s
  one-line errors, the missing-module diagnosis;
- `simulate_task` against kbt.sim on a tiny world.

test_evolve_cli.py drives the same evaluators end to end (kills, a real
multi-process Dask cluster) in subprocesses.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from kbt.errors import TreeError, UsageError
from kbt.evolve import evaluate
from kbt.evolve.evaluate import (
    DaskEvaluator,
    Evaluator,
    Interrupted,
    PoolEvaluator,
    Task,
    check_scheduler_address,
    make_evaluator,
    mean_fitness,
    simulate_task,
)


def values(text: str, world_json: str, seed: int, start: int, stop: int) -> list[float]:
    """Depends on every argument; `text` may ask for a pause ("sleep:S:...") or a marker file ("mark:DIR:...")."""
    parts = text.split(":")
    if parts[0] == "sleep":
        time.sleep(float(parts[1]))
    elif parts[0] == "mark":
        Path(parts[1], f"{seed}-{start}").write_text("")
        time.sleep(float(parts[2]))
    elif parts[0] == "raise":
        raise ValueError(f"task {seed} failed")
    elif parts[0] == "sigint":  # what a worker does on Ctrl-C (which reaches the whole process group)
        return [float(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)]
    elif parts[0] == "import":
        raise ModuleNotFoundError(f"No module named {parts[1]!r}", name=parts[1])
    return [zlib.crc32(f"{text}|{world_json}|{seed}|{i}".encode()) / 2 ** 32 for i in range(start, stop)]


def as_tuple(text, world_json, seed, start, stop):
    return tuple(values(text, world_json, seed, start, stop))


CALLS: list[tuple] = []  # tasks a Dask worker thread (in this process) ran


def counted(text, world_json, seed, start, stop):
    CALLS.append((text, seed, start, stop))
    return values(text, world_json, seed, start, stop)


TASKS = [Task("a", 1, 0, 3), Task("b", 1, 0, 3), Task("a", 2, 3, 5), Task("sleep:0.4:c", 7, 0, 2),
         Task("d", 1, 5, 6), Task("a", 1, 0, 3)]


def direct(tasks, world_json="W"):
    return [values(t.text, world_json, t.seed, t.start, t.stop) for t in tasks]


class Seen:
    def __init__(self):
        self.done: list[int] = []

    def __call__(self, n):
        self.done.append(n)


# ---------------------------------------------------------------------------- this process


def test_evaluator_runs_tasks_in_order_and_reports_each():
    got = []

    def fn(*args):
        got.append(args)
        return values(*args)

    seen = Seen()
    ev = Evaluator("W", fn)
    assert ev.description == "this process" and ev.world_json == "W" and ev.fn is fn
    assert ev.map(TASKS, on_result=seen) == direct(TASKS)
    assert got == [(t.text, "W", t.seed, t.start, t.stop) for t in TASKS]
    assert seen.done == [1, 2, 3, 4, 5, 6]
    assert ev.map(TASKS[:2]) == direct(TASKS[:2])  # the defaults: never stop, ignore progress
    assert evaluate._never() is False and evaluate._ignore(3) is None
    assert Evaluator("W").fn is simulate_task
    with Evaluator("W", fn) as inside:
        assert isinstance(inside, Evaluator) and inside.map([]) == []


def test_evaluator_stops_before_the_next_task():
    seen = Seen()
    ev = Evaluator("W", values)
    with pytest.raises(Interrupted) as info:
        ev.map(TASKS, lambda: len(seen.done) >= 2, seen)
    assert seen.done == [1, 2]
    assert str(info.value) == "interrupted" and info.value.exit_code == 130
    assert Interrupted("x").exit_code == 130 and Interrupted("x", 143).exit_code == 143


def test_mean_fitness_is_numpys_mean_as_a_float():
    runs = [0.1, 0.2, 0.7, 1e-9, 3.0]
    assert mean_fitness(runs) == float(np.mean(runs)) and type(mean_fitness(runs)) is float
    assert mean_fitness([2.0]) == 2.0 and mean_fitness((1, 2)) == 1.5


def test_simulate_task_is_the_simulators_fitness_of_exactly_its_runs():
    from kbt.format import format_tree
    from kbt.io import read_tree
    from kbt.sim import World, simulate

    world = {"test_length": 8.0, "grid_cols": 2, "grid_rows": 2, "batch": 3}
    text = format_tree(read_tree(str(Path(__file__).parent.parent / "trees" / "paper_fig5.bt")), True).strip()
    got = simulate_task(text, json.dumps(world), 3, 1, 5)
    want = [float(r.fitness) for r in simulate(__import__("kbt.parse").parse.parse_tree(text),
                                                World.from_dict(world), 3, range(1, 5))]
    assert got == want and len(got) == 4 and all(type(f) is float for f in got)
    assert simulate_task(text, json.dumps(world), 3, 2, 3) == want[1:2]
    with pytest.raises(TreeError) as info:
        simulate_task("seqm2(mf(), ", json.dumps(world), 3, 0, 1)
    assert "<evaluation task>" in str(info.value)


# ---------------------------------------------------------------------------- worker processes


@pytest.fixture(scope="module")
def pool():
    with PoolEvaluator("W", 2, values) as ev:
        yield ev


def test_pool_gives_the_same_results_in_task_order(pool):
    assert pool.description == "2 local worker processes" and pool.world_json == "W" and pool.fn is values
    assert pool.pool._max_workers == 2
    seen = Seen()
    # the slow task finishes after the ones submitted later
    assert pool.map(TASKS, on_result=seen) == direct(TASKS) == Evaluator("W", values).map(TASKS)
    assert seen.done == sorted(seen.done) and seen.done[-1] == len(TASKS) and seen.done[0] >= 0
    assert pool.map(TASKS[:1]) == direct(TASKS[:1])
    # spawned workers (safe with threads in this process) that leave Ctrl-C to their parent
    assert pool.pool._mp_context.get_start_method() == "spawn"
    assert pool.map([Task("sigint", 1, 0, 1)] * 2) == [[1.0], [1.0]]
    assert PoolEvaluator("W", 2).fn is simulate_task


def test_pool_reports_a_finished_task_at_once_not_at_the_next_poll(pool):
    """The wait returns at the first task to finish: progress is reported then, while a slow task
    still runs, not only when the 0.2 s poll interval has passed (up to 3 tries: the machine may be busy)."""
    tasks = [Task("a", 1, 0, 1), Task("sleep:0.6:b", 1, 0, 1)]
    firsts = []
    for _ in range(3):
        calls: list[tuple[float, int]] = []
        t0 = time.monotonic()
        assert pool.map(tasks, on_result=lambda n, calls=calls: calls.append((time.monotonic(), n))) == direct(tasks)
        firsts.append(min(t for t, n in calls if n == 1) - t0)
        if firsts[-1] < 0.15:
            break
    assert min(firsts) < 0.15, firsts


def ctrl_c_on_poll(n: int):
    """A should_stop that raises KeyboardInterrupt (a Ctrl-C) on its n-th call."""
    polls = []

    def stop():
        polls.append(1)
        if len(polls) >= n:
            raise KeyboardInterrupt
        return False

    return stop


def test_pool_cancels_the_rest_on_ctrl_c(pool, tmp_path):
    tasks = [Task(f"mark:{tmp_path}:0.3", 1, i, i + 1) for i in range(12)]
    stop = ctrl_c_on_poll(4)

    with pytest.raises(KeyboardInterrupt):
        pool.map(tasks, stop)
    pool.map([Task("e", 1, 0, 1)])
    time.sleep(0.4)
    assert _markers(tmp_path) < 12


def _markers(d: Path) -> int:
    return len(os.listdir(d))


def test_pool_stops_soon_and_cancels_what_has_not_started(pool, tmp_path):
    tasks = [Task(f"mark:{tmp_path}:0.6", 1, i, i + 1) for i in range(10)]
    polls = []

    def stop():
        polls.append(time.monotonic())
        return polls[-1] - polls[0] > 0.9

    t0 = time.monotonic()
    with pytest.raises(Interrupted) as info:
        pool.map(tasks, stop)
    # noticed within a poll interval (0.2 s), not when a task ends
    assert str(info.value) == "interrupted" and info.value.exit_code == 130
    assert len(polls) >= 4 and time.monotonic() - t0 < 3.0
    # the queued tasks were cancelled: after the pool has run one more task, no more have started
    assert pool.map([Task("e", 1, 0, 1)]) == direct([Task("e", 1, 0, 1)])
    time.sleep(0.7)
    started = _markers(tmp_path)
    assert 2 <= started <= 7, started


def test_pool_passes_a_tasks_error_on(pool):
    # (the other tasks still run: the error is raised when the results are collected)
    with pytest.raises(ValueError, match="task 4 failed"):
        pool.map([Task("a", 1, 0, 1), Task("raise", 4, 0, 1), Task("b", 1, 0, 1)])
    assert pool.map([Task("e", 1, 0, 1)]) == direct([Task("e", 1, 0, 1)])  # still usable


@contextlib.contextmanager
def _ctrl_c_as_python_sets_it():
    """SIGINT raising KeyboardInterrupt, Python's default.  A process that ignores SIGINT (a shell's
    background job, mutmut's workers) hands that on to the workers it spawns, which then ignore
    Ctrl-C whatever kbt does: checked so, the workers' own set-up would go untested."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def test_closing_a_pool_stops_its_workers():
    # (its own pool: mutation testing attributes a module fixture's set-up to one test only)
    with _ctrl_c_as_python_sets_it():
        _closing_a_pool_stops_its_workers()


def _closing_a_pool_stops_its_workers():
    ev = PoolEvaluator("W", 2, values)
    assert ev.pool._mp_context.get_start_method() == "spawn"
    assert ev.map([Task("sigint", 1, 0, 1)]) == [[1.0]]  # workers leave Ctrl-C to their parent
    assert ev.map([Task("x", 1, 0, 2), Task("y", 1, 0, 2)]) == direct([Task("x", 1, 0, 2), Task("y", 1, 0, 2)])
    procs = list(ev.pool._processes.values())
    assert len(procs) >= 1
    ev.close()
    assert all(not p.is_alive() for p in procs)  # waited for
    with pytest.raises(RuntimeError):
        ev.pool.submit(values, "x", "W", 1, 0, 1)


# ---------------------------------------------------------------------------- make_evaluator


def test_make_evaluator_chooses_from_the_options(monkeypatch):
    ev = make_evaluator("W")
    assert type(ev) is Evaluator and ev.fn is simulate_task and ev.world_json == "W"
    for workers in (0, 1):
        assert type(make_evaluator("W", workers, fn=values)) is Evaluator
    assert type(make_evaluator("W", 1, "", fn=values)) is Evaluator
    ev = make_evaluator("J", 3, fn=values)
    try:
        assert type(ev) is PoolEvaluator and ev.pool._max_workers == 3 and ev.fn is values
        assert ev.world_json == "J" and ev.description == "3 local worker processes"
    finally:
        ev.close()
    made = []

    class Recorded:
        def __init__(self, *args):
            made.append(args)

    monkeypatch.setattr(evaluate, "DaskEvaluator", Recorded)
    make_evaluator("J", 4, "tcp://h:1", fn=values)
    make_evaluator("J", 1, "tcp://h:2", 3.5)
    assert made == [("J", "tcp://h:1", values, 20.0), ("J", "tcp://h:2", simulate_task, 3.5)]


# ---------------------------------------------------------------------------- Dask


@contextlib.contextmanager
def _cluster(workers: int):
    from distributed import LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=2, processes=False, protocol="tcp",
                      host="127.0.0.1", dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def dask_address():
    with _cluster(1) as address:
        yield address


def test_dask_gives_the_same_results_in_task_order_and_computes_a_repeated_task_once(dask_address):
    CALLS.clear()
    with DaskEvaluator("W", dask_address, counted, 5.0) as ev:
        assert ev.description == f"Dask scheduler {dask_address}" and ev.address == dask_address
        assert ev.world_json == "W" and ev.fn is counted
        seen = Seen()
        assert ev.map(TASKS, on_result=seen) == direct(TASKS)
        assert sorted(CALLS) == sorted({(t.text, t.seed, t.start, t.stop) for t in TASKS})  # "a" 1 0..3 once
        assert seen.done == sorted(set(seen.done)) and seen.done[-1] == len(TASKS)
        assert ev.map([]) == []
    from distributed.client import _get_global_client

    with DaskEvaluator("W", dask_address, as_tuple, 5.0) as ev:
        assert _get_global_client() is None  # not made every Dask user's default client
        got = ev.map(TASKS[:2])
        assert got == direct(TASKS[:2]) and all(type(r) is list for r in got)


def test_dask_reports_a_single_task(dask_address):
    seen = Seen()
    with DaskEvaluator("W", dask_address, values, 5.0) as ev:
        assert ev.map([Task("sleep:0.2:s", 1, 0, 1)], on_result=seen) == direct([Task("sleep:0.2:s", 1, 0, 1)])
    assert seen.done == [1]


def test_dask_stops_soon_and_cancels_the_rest(dask_address):
    CALLS.clear()
    tasks = [Task("sleep:0.3:x", 9, i, i + 1) for i in range(20)]
    polls = []

    def stop():
        polls.append(time.monotonic())
        return polls[-1] - polls[0] > 0.35

    with DaskEvaluator("W", dask_address, counted, 5.0) as ev:
        with pytest.raises(Interrupted) as info:
            ev.map(tasks, stop)
        assert str(info.value) == "interrupted" and info.value.exit_code == 130
        assert len(polls) >= 4  # polled every 0.05 s while nothing finished
        time.sleep(1.5)  # uncancelled, 2 threads would have started 12 or more by now
        assert len(CALLS) <= 6, len(CALLS)


def test_dask_cancels_the_rest_on_ctrl_c(dask_address):
    CALLS.clear()
    stop = ctrl_c_on_poll(4)

    with DaskEvaluator("W", dask_address, counted, 5.0) as ev:
        with pytest.raises(KeyboardInterrupt) as info:
            ev.map([Task("sleep:0.3:z", 9, i, i + 1) for i in range(20)], stop)
        # (the traceback keeps map's futures alive, as while a caller reports the interruption:
        # futures nobody holds would be released, which stops them too)
        time.sleep(1.5)  # uncancelled, 2 threads would have started 10 or more by now
        assert len(CALLS) <= 6, len(CALLS)
        assert info.traceback


def test_dask_defaults(monkeypatch):
    seen = []

    def check(address, timeout):
        seen.append((address, timeout))
        raise UsageError("checked")

    monkeypatch.setattr(evaluate, "check_scheduler_address", check)
    with pytest.raises(UsageError, match="checked"):
        DaskEvaluator("W", "tcp://h:1")
    assert seen == [("tcp://h:1", 20.0)]


def test_dask_errors(dask_address):
    with DaskEvaluator("W", dask_address, values, 5.0) as ev:
        with pytest.raises(UsageError) as info:
            ev.map([Task("a", 1, 0, 1), Task("import:kbt_elsewhere", 1, 0, 1)])
        assert str(info.value) == (f"--scheduler {dask_address}: the Dask scheduler or a worker cannot import "
                                   "'kbt_elsewhere'; install kbt where they run")
        with pytest.raises(ValueError, match="task 5 failed"):
            ev.map([Task("raise", 5, 0, 1)])
        assert ev.map([Task("a", 1, 0, 2)]) == direct([Task("a", 1, 0, 2)])  # still usable
    with DaskEvaluator("W", dask_address) as ev:
        assert ev.fn is simulate_task


def test_dask_without_workers_is_a_one_line_error():
    with _cluster(0) as address:
        t0 = time.monotonic()
        with pytest.raises(UsageError) as info:
            make_evaluator("W", 1, address, 0.5, values)
        assert str(info.value) == (f"--scheduler {address}: no Dask worker joined within 0.5 s; "
                                   f"start some with: dask worker {address}")
        assert time.monotonic() - t0 < 10


def test_dask_scheduler_that_does_not_speak_dask():
    """A port that accepts connections and closes them at once: Dask's client gives up within its timeout."""
    import threading

    with socket.create_server(("127.0.0.1", 0)) as server:
        server.settimeout(0.1)
        stop = threading.Event()

        def serve():
            while not stop.is_set():
                with contextlib.suppress(OSError):
                    server.accept()[0].close()

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        try:
            with pytest.raises(UsageError) as info:
                DaskEvaluator("W", address, values, 0.5)
        finally:
            stop.set()
            thread.join()
        assert str(info.value).startswith(f"--scheduler {address}: cannot connect to a Dask scheduler: ")
        assert "\n" not in str(info.value)


def test_dask_scheduler_that_never_answers_is_given_up_within_the_timeout():
    """The connection and Dask's handshake succeed, the scheduler's first answer never comes:
    the client gives up after the evaluator's timeout, not after Dask's own default (here 60 s)."""
    import asyncio

    import dask
    from distributed import LocalCluster

    async def never(*args, **kwargs):
        await asyncio.sleep(3600)

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=":0") as cluster:
        cluster.scheduler.handlers["identity"] = never  # the client's first request
        address = cluster.scheduler_address
        with dask.config.set({"distributed.comm.timeouts.connect": "60s"}):
            t0 = time.monotonic()
            with pytest.raises(UsageError) as info:
                DaskEvaluator("W", address, values, 1.0)
            took = time.monotonic() - t0
    assert str(info.value) == f"--scheduler {address}: cannot connect to a Dask scheduler: no answer within 1 s"
    assert 0.9 < took < 20, took


@pytest.mark.parametrize("address, message", [
    ("nonsense", "not a Dask address (missing port number in address 'nonsense'); expected e.g. tcp://10.0.0.5:8786"),
    ("tcp://127.0.0.1:x", ("not a Dask address (invalid literal for int() with base 10: 'x'); "
                          "expected e.g. tcp://10.0.0.5:8786")),
    ("tcp://:8786", "not a Dask address (host and port 1..65535 needed); expected e.g. tcp://10.0.0.5:8786"),
    ("tcp://127.0.0.1:0", "not a Dask address (host and port 1..65535 needed); expected e.g. tcp://10.0.0.5:8786"),
    ("tcp://127.0.0.1:65536", ("not a Dask address (host and port 1..65535 needed); "
                              "expected e.g. tcp://10.0.0.5:8786")),
    ("tcp://127.0.0.1:65535", "cannot connect to a Dask scheduler: Connection refused"),
    ("tcp://127.0.0.1:1", "cannot connect to a Dask scheduler: Connection refused"),
    ("tls://127.0.0.1:1", "cannot connect to a Dask scheduler: Connection refused"),
    ("ws://127.0.0.1:1", "cannot connect to a Dask scheduler: Connection refused"),
    ("wss://127.0.0.1:1", "cannot connect to a Dask scheduler: Connection refused"),
    ("tcp://no-such-host.invalid:8786", ("cannot connect to a Dask scheduler: unknown host 'no-such-host.invalid' "
                                        "(Name or service not known)")),
    (5, "not a Dask address (expected str, got 'int'); expected e.g. tcp://10.0.0.5:8786"),
])
def test_bad_scheduler_addresses_are_one_line_errors(address, message):
    with pytest.raises(UsageError) as info:
        check_scheduler_address(address)
    assert str(info.value) == f"--scheduler {address}: {message}"
    with pytest.raises(UsageError) as info:
        DaskEvaluator("W", address, values, 0.5)
    assert str(info.value) == f"--scheduler {address}: {message}"


def test_scheduler_address_checks(monkeypatch):
    # schemes without a TCP port are left to Dask
    for address in ("inproc://192.0.2.1/1/1", "ucx://127.0.0.1:1"):
        assert check_scheduler_address(address) is None
    # a listening port passes; the connection attempt's timeout is the option's, within 0.1..5 s
    with socket.create_server(("127.0.0.1", 0)) as server:
        assert check_scheduler_address(f"tcp://127.0.0.1:{server.getsockname()[1]}") is None
    seen = []

    def connect(addr, timeout):
        seen.append((addr, timeout))
        raise TimeoutError("timed out")

    monkeypatch.setattr(socket, "create_connection", connect)
    for t in (20.0, 5.0, 1.5, 0.1, 0.01):
        with pytest.raises(UsageError) as info:
            check_scheduler_address("tcp://10.1.2.3:8786", t)
        assert str(info.value) == "--scheduler tcp://10.1.2.3:8786: cannot connect to a Dask scheduler: timed out"
    check = []
    with contextlib.suppress(UsageError):
        check_scheduler_address("tcp://10.1.2.3:8787")
    check.append(seen[-1])
    assert [s for s in seen[:-1]] == [(("10.1.2.3", 8786), t) for t in (5.0, 5.0, 1.5, 0.1, 0.1)]
    assert check == [(("10.1.2.3", 8787), 5.0)]

    def refuse(addr, timeout):
        raise OSError(111, "Connection refused")

    monkeypatch.setattr(socket, "create_connection", refuse)
    with pytest.raises(UsageError) as info:
        check_scheduler_address("tcp://10.1.2.3:8786")
    assert str(info.value) == "--scheduler tcp://10.1.2.3:8786: cannot connect to a Dask scheduler: Connection refused"


def test_missing_module_is_found_along_causes_and_contexts():
    m = ModuleNotFoundError("No module named 'x'", name="x")
    assert evaluate._missing_module(m) == "x"
    assert evaluate._missing_module(None) is None
    assert evaluate._missing_module(ValueError("no")) is None
    try:
        try:
            raise m
        except ModuleNotFoundError:
            raise RuntimeError("while unpickling")
    except RuntimeError as err:
        assert evaluate._missing_module(err) == "x"
    err = RuntimeError("caused")
    err.__cause__ = ValueError("deeper")
    err.__cause__.__cause__ = ModuleNotFoundError("y", name="y")
    assert evaluate._missing_module(err) == "y"
    err = RuntimeError("both")
    err.__cause__ = ModuleNotFoundError("c", name="c")
    err.__context__ = ModuleNotFoundError("d", name="d")
    assert evaluate._missing_module(err) == "c"  # the cause first

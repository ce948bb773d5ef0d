"""Fitness evaluation: in this process, on local worker processes, or on a Dask cluster.

A task is plain data: the tree's canonical DSL text, the world as JSON, the
simulation seed and the range of run indices.  A worker parses the text with
kbt's parser (never `eval`, never pickled trees) and calls the simulator.  The
simulator's result depends only on (tree, world, seed, run index), so a task
gives the same number wherever it runs, and the three evaluators give
identical results for any number of workers.

A task's result is the list of its runs' fitness values.
`Evaluator.map(tasks, should_stop, on_result)` returns the results in task
order and raises `Interrupted` soon after `should_stop()` turns true, leaving
nothing running behind it.  `Evaluator.start(tasks).wait(should_stop,
on_result)` is the same in two steps: the worker evaluators set each task
going as `tasks` yields it, so the caller can do other work (prepare the
next tasks, write files) while the workers simulate; the in-process one
runs everything in `wait`.  `Evaluator.workers` is how many tasks can run at
once (the loop splits evaluations into smaller tasks when it is above 1).
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import json
import multiprocessing
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import KbtError, UsageError
from ..workers import worker_init


@dataclass(frozen=True)
class Task:
    text: str  # canonical compact DSL
    seed: int
    start: int  # run indices start..stop-1
    stop: int


class Interrupted(KbtError):
    """Evolution stopped on a signal; the last complete checkpoint is intact."""

    def __init__(self, message: str, exit_code: int = 130):
        super().__init__(message)
        self.exit_code = exit_code


TaskFn = Callable[[str, str, int, int, int], list[float]]
Poll = Callable[[], bool]
OnResult = Callable[[int], None]  # called with the number of tasks finished so far


@functools.lru_cache(maxsize=8)
def _world(world_json: str):
    from ..sim import World

    return World.from_dict(json.loads(world_json))


@functools.lru_cache(maxsize=256)
def _tree(text: str):
    from ..parse import parse_tree

    return parse_tree(text, "<evaluation task>")


def simulate_task(text: str, world_json: str, seed: int, start: int, stop: int) -> list[float]:
    """Derated fitness of the tree `text` in each of runs start..stop-1 (runs in workers)."""
    from ..sim import simulate

    return [float(r.fitness) for r in simulate(_tree(text), _world(world_json), seed, range(start, stop))]


def mean_fitness(runs: Sequence[float]) -> float:
    """An individual's fitness from its runs, computed as `kbt.sim.evaluate` does."""
    return float(np.mean(runs))


def _never() -> bool:
    return False


def _ignore(done: int) -> None:
    pass


class Started:
    """Tasks handed to an evaluator; `wait` gives their results in task order, `cancel` drops them."""

    def __init__(self, evaluator: Evaluator, tasks: list[Task]):
        self.evaluator = evaluator
        self.tasks = tasks

    def wait(self, should_stop: Poll = _never, on_result: OnResult = _ignore) -> list[list[float]]:
        return self.evaluator.map(self.tasks, should_stop, on_result)

    def cancel(self) -> None:
        pass


class Evaluator:
    """Runs tasks in this process, one after another."""

    description = "this process"
    workers = 1

    def __init__(self, world_json: str, fn: TaskFn = simulate_task):
        self.world_json = world_json
        self.fn = fn

    def map(self, tasks: Sequence[Task], should_stop: Poll = _never,
            on_result: OnResult = _ignore) -> list[list[float]]:
        out = []
        for i, t in enumerate(tasks):
            if should_stop():
                raise Interrupted("interrupted")
            out.append(self.fn(t.text, self.world_json, t.seed, t.start, t.stop))
            on_result(i + 1)
        return out

    def start(self, tasks: Iterable[Task]) -> Started:
        """The tasks, to run when waited for (in this process nothing runs before)."""
        return Started(self, list(tasks))

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# One worker mechanism for every command (kbt.workers): ignore SIGINT, leave when orphaned.
_worker_init = worker_init


class PoolEvaluator(Evaluator):
    """Runs tasks on `workers` local processes (spawned: safe with threads, same on every OS)."""

    def __init__(self, world_json: str, workers: int, fn: TaskFn = simulate_task):
        super().__init__(world_json, fn)
        self.description = f"{workers} local worker processes"
        self.workers = workers
        self.pool = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init)

    def map(self, tasks: Sequence[Task], should_stop: Poll = _never,
            on_result: OnResult = _ignore) -> list[list[float]]:
        return self.start(tasks).wait(should_stop, on_result)

    def start(self, tasks: Iterable[Task]) -> Started:
        """Each task submitted as `tasks` yields it."""
        futures: list[cf.Future] = []
        try:
            for t in tasks:
                futures.append(self.pool.submit(self.fn, t.text, self.world_json, t.seed, t.start, t.stop))
        except BaseException:
            _cancel(futures)
            raise
        return _PoolStarted(self, futures)

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _PoolStarted(Started):
    def __init__(self, evaluator: PoolEvaluator, futures: list[cf.Future]):
        super().__init__(evaluator, [])
        self.futures = futures

    def wait(self, should_stop: Poll = _never, on_result: OnResult = _ignore) -> list[list[float]]:
        futures = self.futures
        pending = set(futures)
        try:
            while pending:
                if should_stop():
                    raise Interrupted("interrupted")
                _, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                on_result(len(futures) - len(pending))
            return [f.result() for f in futures]
        except BaseException:
            self.cancel()
            raise

    def cancel(self) -> None:
        _cancel(self.futures)


def _cancel(futures: list[cf.Future]) -> None:
    for f in futures:
        f.cancel()


class DaskEvaluator(Evaluator):
    """Runs tasks on a Dask distributed cluster (`dask scheduler` + `dask worker`s).

    The scheduler and the workers need kbt installed: tasks name the function
    `simulate_task` by reference, and the scheduler unpickles task graphs.
    If a worker dies mid-task the scheduler runs the task again elsewhere;
    results do not depend on where a task ran.
    """

    def __init__(self, world_json: str, address: str, fn: TaskFn = simulate_task, timeout: float = 20.0):
        super().__init__(world_json, fn)
        from distributed import Client

        self.address = address
        check_scheduler_address(address, timeout)
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as err:  # (a scheduler that never answers: a TimeoutError without text)
            why = str(err) or f"no answer within {timeout:g} s"
            raise UsageError(f"--scheduler {address}: cannot connect to a Dask scheduler: {why}") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            self.client.close()
            raise UsageError(f"--scheduler {address}: no Dask worker joined within {timeout:g} s; "
                             f"start some with: dask worker {address}") from None
        self.description = f"Dask scheduler {address}"
        self.workers = max(1, sum(self.client.nthreads().values()))

    def map(self, tasks: Sequence[Task], should_stop: Poll = _never,
            on_result: OnResult = _ignore) -> list[list[float]]:
        return self.start(tasks).wait(should_stop, on_result)

    def start(self, tasks: Iterable[Task]) -> Started:
        """Each task submitted as `tasks` yields it."""
        # pure=True: a task's key is a hash of its arguments, so a repeated
        # task is computed once; results are pure functions of the arguments.
        futures: list = []
        try:
            for t in tasks:
                futures.append(self.client.submit(self.fn, t.text, self.world_json, t.seed, t.start, t.stop,
                                                  pure=True))
        except BaseException:
            self.client.cancel(futures)
            raise
        return _DaskStarted(self, futures)

    def close(self) -> None:
        self.client.close()


class _DaskStarted(Started):
    def __init__(self, evaluator: DaskEvaluator, futures: list):
        super().__init__(evaluator, [])
        self.dask = evaluator
        self.futures = futures

    def wait(self, should_stop: Poll = _never, on_result: OnResult = _ignore) -> list[list[float]]:
        futures = self.futures
        try:
            done = 0
            while done < len(futures):
                if should_stop():
                    raise Interrupted("interrupted")
                now = sum(f.done() for f in futures)
                if now != done:
                    done = now
                    on_result(done)
                else:
                    time.sleep(0.05)
            return [list(f.result()) for f in futures]
        except Exception as err:
            self.cancel()
            missing = _missing_module(err)
            if missing:
                raise UsageError(f"--scheduler {self.dask.address}: the Dask scheduler or a worker cannot import "
                                 f"{missing!r}; install kbt where they run") from None
            raise
        except BaseException:
            self.cancel()
            raise

    def cancel(self) -> None:
        self.dask.client.cancel(self.futures)


def check_scheduler_address(address: str, timeout: float = 20.0) -> None:
    """A one-line UsageError, quickly, unless `address` names a reachable Dask scheduler address.

    Malformed addresses, hosts that do not resolve and TCP ports nobody
    listens on are refused before Dask's client retries until its timeout.
    """
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address)
    except (ValueError, TypeError) as err:
        raise UsageError(f"--scheduler {address}: not a Dask address ({err}); "
                         "expected e.g. tcp://10.0.0.5:8786") from None
    if scheme not in ("tcp", "tls", "ws", "wss"):
        return  # inproc, ucx: nothing to check here
    try:
        host, port = parse_host_port(loc)
    except (ValueError, TypeError) as err:
        raise UsageError(f"--scheduler {address}: not a Dask address ({err}); "
                         "expected e.g. tcp://10.0.0.5:8786") from None
    if not host or not 0 < int(port) < 65536:
        raise UsageError(f"--scheduler {address}: not a Dask address (host and port 1..65535 needed); "
                         "expected e.g. tcp://10.0.0.5:8786")
    try:
        with socket.create_connection((host, int(port)), timeout=max(0.1, min(timeout, 5.0))):
            pass
    except socket.gaierror as err:
        raise UsageError(f"--scheduler {address}: cannot connect to a Dask scheduler: unknown host {host!r} "
                         f"({err.strerror})") from None
    except OSError as err:
        raise UsageError(f"--scheduler {address}: cannot connect to a Dask scheduler: "
                         f"{err.strerror or err}") from None


def _missing_module(err: BaseException | None) -> str | None:
    """The module a remote unpickling failed to import, if that is what went wrong."""
    while err is not None:
        if isinstance(err, ModuleNotFoundError):
            return err.name
        err = err.__cause__ or err.__context__
    return None


def make_evaluator(world_json: str, workers: int = 1, scheduler: str | None = None,
                   scheduler_timeout: float = 20.0, fn: TaskFn = simulate_task) -> Evaluator:
    if scheduler:
        return DaskEvaluator(world_json, scheduler, fn, scheduler_timeout)
    if workers > 1:
        return PoolEvaluator(world_json, workers, fn)
    return Evaluator(world_json, fn)

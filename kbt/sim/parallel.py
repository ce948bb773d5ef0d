"""Running many runs on local worker processes.

The unit of work is what `kbt.sim.engine.units_of` says (a whole batch for
pymunk, one run for kbt's engine), so a run's result is the same on any
number of workers: each worker simulates exactly what `simulate` would.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from ..nodes import Node
from .engine import RunResult, _check_runs, run_unit, units_of
from .world import World


def _run_units(tree: Node, world: World, seed: int, units: list[list[int]], record: list[bool]) -> list[list[RunResult]]:
    return [run_unit(tree, world, seed, u, rec) for u, rec in zip(units, record)]


def simulate_many(tree: Node, world: World, seed: int, runs: Iterable[int], *, workers: int = 1,
                  record: Callable[[int], bool] | bool = False,
                  on_batch: Callable[[list[RunResult]], None] | None = None) -> list[RunResult]:
    """Results of `runs` (in that order), units of work spread over `workers` processes.

    `record(run)` says whether to record run `run`'s trajectories (a pymunk
    batch is recorded whole if any of its runs is wanted); `on_batch` is
    called with each unit's results as it completes (for progress bars).
    """
    wanted = _check_runs(runs, seed)
    units = units_of(world, wanted)
    want = record if callable(record) else (lambda r: bool(record))
    recs = [any(want(r) for r in u) for u in units]
    done: dict[int, RunResult] = {}

    def take(results: list[RunResult]) -> None:
        done.update((r.run, r) for r in results)
        if on_batch is not None:
            on_batch(results)

    if workers <= 1 or len(units) <= 1:
        for u, rec in zip(units, recs):
            take(run_unit(tree, world, seed, u, rec))
    else:
        from ..workers import worker_pool

        # Tasks of a few units each (one run is a few ms with kbt's engine); results do not depend on it.
        size = max(1, len(units) // (4 * workers))
        chunks = [(units[i:i + size], recs[i:i + size]) for i in range(0, len(units), size)]
        # kbt.workers: spawned workers that ignore Ctrl-C, leave when orphaned, and are stopped at once
        # when this block is left by Ctrl-C, SIGTERM or an error.
        with worker_pool(min(workers, len(chunks))) as pool:
            futures = [pool.submit(_run_units, tree, world, seed, u, rec) for u, rec in chunks]
            for f in futures:
                for results in f.result():
                    take(results)
    return [done[r] for r in wanted]


def total_runs(world: World, runs: Iterable[int]) -> int:
    """How many runs simulating `runs` simulates (whole pymunk batches count whole)."""
    return sum(len(u) for u in units_of(world, list(runs)))

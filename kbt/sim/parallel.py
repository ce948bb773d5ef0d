"""Running the batches of many runs on local worker processes.

The unit of work is a whole batch (kbt.sim.engine), so a run's result is the
same on any number of workers: each worker simulates exactly what
`simulate` would.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from ..nodes import Node
from ..workers import worker_pool
from .engine import RunResult, _check_runs, batches_of, run_batch
from .world import World


def simulate_many(tree: Node, world: World, seed: int, runs: Iterable[int], *, workers: int = 1,
                  record: Callable[[int], bool] | bool = False,
                  on_batch: Callable[[list[RunResult]], None] | None = None) -> list[RunResult]:
    """Results of `runs` (in that order), batches spread over `workers` processes.

    `record(batch)` says whether to record a batch's trajectories; `on_batch`
    is called with each batch's results as it completes (for progress bars).
    """
    wanted = _check_runs(runs, seed)
    batches = batches_of(world, wanted)
    want_record = record if callable(record) else (lambda b: bool(record))
    done: dict[int, RunResult] = {}

    def take(results: list[RunResult]) -> None:
        done.update((r.run, r) for r in results)
        if on_batch is not None:
            on_batch(results)

    if workers <= 1 or len(batches) <= 1:
        for b in batches:
            take(run_batch(tree, world, seed, b, want_record(b)))
    else:
        # kbt.workers: spawned workers that ignore Ctrl-C, leave when orphaned, and are stopped at once
        # when this block is left by Ctrl-C, SIGTERM or an error.
        with worker_pool(min(workers, len(batches))) as pool:
            futures = [pool.submit(run_batch, tree, world, seed, b, want_record(b)) for b in batches]
            for f in futures:
                take(f.result())
    return [done[r] for r in wanted]

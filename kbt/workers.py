"""Local worker processes: one mechanism for every command that uses them (kbt sim, kbt evolve).

Workers are spawned (not forked: the parent may hold threads), ignore SIGINT
(Ctrl-C reaches the whole process group; the parent decides), and leave on
their own when orphaned (a parent killed with SIGKILL cannot shut them down).
`worker_pool` stops its workers at once when the block is left by an
exception (Ctrl-C, SIGTERM, an error): a running task is not waited for, and
a second Ctrl-C during that stop cannot interrupt it half-way.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported when a pool is made: commands that never make one start faster
    import concurrent.futures as cf

ORPHAN_POLL = 0.25  # s between a worker's checks that its parent is alive
# Set once a pool has been stopped mid-task: its result pipe may hold half a message from a
# terminated worker, and concurrent.futures' exit hook would wait forever for the rest.
stopped_mid_task = False


def worker_init() -> None:
    """Initializer of every worker process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), daemon=True,
                     name="kbt-orphan-watch").start()


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL)
    os._exit(1)


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def workers_note(requested: int, option: str = "--workers") -> str | None:
    """A note for the user when `requested` workers exceed this machine's cores, else None."""
    cores = cpu_count()
    if requested > cores:
        return (f"note: {option} {requested} is more than the {cores} CPU core{'s' * (cores != 1)} here: "
                "extra workers add memory, not speed")
    return None


def new_pool(workers: int) -> cf.ProcessPoolExecutor:
    import concurrent.futures as cf
    import multiprocessing

    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=worker_init)


def stop_pool(pool: cf.ProcessPoolExecutor, timeout: float = 2.0) -> None:
    """Stop `pool` now: cancel what has not started, terminate the workers (SIGTERM, then SIGKILL)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + timeout
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT ignored inside (main thread only): a second Ctrl-C cannot break a cleanup in half."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A pool of `workers` spawned processes; on leaving by an exception its workers are stopped at once."""
    pool = new_pool(workers)
    try:
        yield pool
    except BaseException:
        global stopped_mid_task
        with _signals_held():
            stop_pool(pool)
        stopped_mid_task = True
        raise
    else:
        pool.shutdown(wait=True)

"""Evolution draws only from its lineages' own streams, never from the process-wide `random`.

DEAP's operators and kbt's tree generators call the `random` module's
functions.  A Dask client's IO thread draws from that same generator when it
sends a message of more than ten parts (dask.sizeof samples long lists with
`random.sample`), e.g. the releases of a generation's futures, sent while
the next generation is bred.  That made `kbt evolve --scheduler` depend on
timing (the slow test_strategies_on_a_dask_cluster_give_the_same_run failed
under load: one lineage's offspring and `random` state differed).  Here
others' draws are made deterministically in the middle of a lineage's
breeding, from a busy thread, or forbidden outright; every output file must
be the undisturbed run's, for any number of workers and any order in which
the evaluations are computed.
"""

from __future__ import annotations

import random
import sys
import threading

import deap.tools
import pytest
import test_evolve_fast
from test_evolve_speedups import Workers, files

from kbt.evolve.evaluate import Interrupted
from kbt.evolve.run import Evolution, EvolveConfig

out = test_evolve_fast.out  # the fixture: a fresh output folder, in memory where possible

CFG = EvolveConfig(generations=5, population=8, lineages=2, final_runs=4, seed=11, hof_size=5,
                   world={"runs": 4}, command="test", strategy="islands", migration_interval=2)


def _cfg(strategy: str) -> EvolveConfig:
    return EvolveConfig(**{**CFG.__dict__, "strategy": strategy})


def _run(out, cfg=CFG, evaluator=None, stop=None) -> dict:
    Evolution(cfg, out, evaluator or Workers(1), should_stop=stop).run()
    return files(out)


@pytest.fixture(scope="module")
def calm(tmp_path_factory):
    """The undisturbed run of each strategy (one in-process worker), computed once."""
    runs: dict[str, dict] = {}

    def get(strategy: str = "islands") -> dict:
        if strategy not in runs:
            runs[strategy] = _run(tmp_path_factory.mktemp(f"calm-{strategy}"), _cfg(strategy))
        return runs[strategy]

    return get


def _intruder(kind: str):
    """One draw from the process-wide generator, as another thread of the process would make it."""
    if kind == "dask.sizeof":
        sizeof = pytest.importorskip("dask.sizeof").sizeof
        return lambda: sizeof([0.5] * 11)  # what Dask's IO thread does to a message of 11 parts
    return random.random


@pytest.mark.parametrize("strategy", ["paper", "noise", "islands"])
@pytest.mark.parametrize("kind", ["random.random", "dask.sizeof"])
def test_draws_from_the_process_wide_random_while_a_lineage_is_bred_change_no_file(out, monkeypatch, calm,
                                                                                   strategy, kind):
    cfg = _cfg(strategy)
    want = calm(strategy)
    draw, real = _intruder(kind), deap.tools.selTournament
    drawn = []

    def tournament_with_an_intruder(*args, **kwargs):
        before = random.getstate()
        draw()  # after the lineage's stream is set, before its tournaments, crossovers and mutations
        drawn.append(random.getstate() != before)
        return real(*args, **kwargs)

    monkeypatch.setattr(deap.tools, "selTournament", tournament_with_an_intruder)
    got = _run(out / "intruded", cfg)
    # The intruder drew from the process-wide generator in every lineage's every breeding.
    assert drawn == [True] * cfg.lineages * (cfg.generations - 1)
    assert got == want


def test_a_thread_drawing_from_the_process_wide_random_all_along_changes_no_file(out, calm):
    want = calm()
    old = sys.getswitchinterval()
    stop, draws = threading.Event(), [0]

    def busy() -> None:
        while not stop.is_set():
            random.random()
            draws[0] += 1

    thread = threading.Thread(target=busy, daemon=True)
    sys.setswitchinterval(1e-6)  # the threads take turns as often as Python lets them
    thread.start()
    try:
        got = _run(out / "busy")
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(old)
    assert draws[0] > 1000
    assert got == want


def _forbid_the_process_wide_random(monkeypatch) -> list[str]:
    """Every function of the `random` module (its hidden generator's methods) raises."""
    names = sorted(n for n in dir(random) if getattr(getattr(random, n), "__self__", None) is random._inst)
    assert {"random", "choice", "randint", "uniform", "seed", "getstate", "setstate", "sample"} <= set(names)

    def forbidden(*args, **kwargs):
        raise AssertionError("drew from the process-wide random")

    for n in names:
        monkeypatch.setattr(random, n, forbidden)
    return names


@pytest.mark.parametrize("stop_at", [None, 4, 25])
def test_evolution_and_resume_never_touch_the_process_wide_random(out, monkeypatch, calm, stop_at):
    want = calm()
    with monkeypatch.context() as m:
        _forbid_the_process_wide_random(m)
        if stop_at is None:
            got = _run(out / "forbidden")
        else:
            calls = {"n": 0}

            def stop() -> int:
                calls["n"] += 1
                return 143 if calls["n"] >= stop_at else 0

            with pytest.raises(Interrupted):
                _run(out / "forbidden", stop=stop)
            Evolution.resume(out / "forbidden", Workers(2)).run()
            got = files(out / "forbidden")
    assert got == want


class Reversed(Workers):
    """Claims `workers` workers and computes each batch of tasks last to first (results in task order)."""

    def map(self, tasks, should_stop=lambda: False, on_result=lambda n: None):
        out = [None] * len(tasks)
        for i in reversed(range(len(tasks))):
            t = tasks[i]
            out[i] = self.fn(t.text, self.world_json, t.seed, t.start, t.stop)
        for i in range(len(tasks)):
            on_result(i + 1)
        return out


@pytest.mark.parametrize("evaluator", [lambda: Workers(2), lambda: Reversed(1), lambda: Reversed(2)],
                         ids=["split", "reversed", "split-reversed"])
def test_split_evaluations_and_any_order_of_computing_them_change_no_file(out, calm, evaluator):
    assert _run(out / "other", CFG, evaluator()) == calm()

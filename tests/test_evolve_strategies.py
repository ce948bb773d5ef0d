"""Search strategies (--strategy paper|noise|islands) and the simulation budget.

Loop mechanics run on a cheap deterministic fitness (as in test_evolve_loop.py);
the real simulator runs each strategy end to end through the CLI: 1 vs 2
workers, and kill/resume.
"""

from __future__ import annotations

import json
import signal
import statistics

import pytest
from test_evolve_cli import ENV, SMALL_WORLD, _cluster, _start, _wait_for_generation, kbt, state
from test_evolve_loop import CFG, Counting, _no_timing, _state

from kbt.errors import UsageError
from kbt.evolve.evaluate import Evaluator, Interrupted, mean_fitness
from kbt.evolve.run import CHECKPOINT, EVAL, Evolution, EvolveConfig, seed_for


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "small.toml"
    path.write_text(SMALL_WORLD)
    return path


def _cfg(**change) -> EvolveConfig:
    return EvolveConfig(**{**CFG.__dict__, **change})


def _run(tmp_path, cfg, name="run", stop=None):
    fn = Counting()
    ev = Evolution(cfg, tmp_path / name, Evaluator("{}", fn), should_stop=stop)
    return ev, ev.run(), fn


@pytest.mark.parametrize("strategy", ["paper", "noise", "islands"])
def test_each_strategy_is_deterministic_and_differs_from_paper(tmp_path, strategy):
    cfg = _cfg(strategy=strategy, migration_interval=2)
    a, _, _ = _run(tmp_path, cfg, "a")
    b, _, _ = _run(tmp_path, cfg, "b")
    assert _state(a.checkpoint()) == _state(b.checkpoint())
    for name in ("best.bt", "final.json", "hall_of_fame.json"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    if strategy != "paper":
        p, _, _ = _run(tmp_path, _cfg(migration_interval=2), "p")
        assert [lin["population"] for lin in p.checkpoint()["lineages"]] != \
               [lin["population"] for lin in a.checkpoint()["lineages"]]


def test_noise_reevaluates_survivors_with_fresh_seeds_and_averages(tmp_path):
    cfg = _cfg(strategy="noise")
    ev, _, fn = _run(tmp_path, cfg)
    per_seed: dict[int, list[str]] = {}
    for text, seed, start, stop in fn.calls:
        if (start, stop) == (0, 3):
            per_seed.setdefault(seed, []).append(text)
    ckpt = ev.checkpoint()
    for li, lin in enumerate(ckpt["lineages"]):
        for p in lin["population"]:
            # fitness is the mean of every evaluation, one per generation since birth
            assert len(p["evals"]) == cfg.generations - p["born"]
            assert p["fitness"] == pytest.approx(statistics.fmean(p["evals"]), abs=0)
            for g, value in zip(range(p["born"], cfg.generations), p["evals"]):
                assert p["tree"] in per_seed[seed_for(cfg.seed, EVAL, li, g)]
                runs = Counting()(p["tree"], "{}", seed_for(cfg.seed, EVAL, li, g), 0, 3)
                assert value == mean_fitness(runs)
        # every individual of every generation is evaluated (the elite included)
        for row in lin["history"]:
            assert row["evaluations"] + row["cached"] == cfg.population
    assert any(len(p["evals"]) > 1 for lin in ckpt["lineages"] for p in lin["population"])


def test_islands_migrate_the_best_to_the_next_lineage_in_a_ring(tmp_path):
    cfg = _cfg(strategy="islands", lineages=3, migration_interval=3, migrants=2)
    seen = {}

    def stop() -> int:
        ev = holder["ev"]
        if ev.generation >= 0:
            seen[ev.generation] = [[(p["tree"], p["fitness"]) for p in lin["population"]]
                                   for lin in ev.checkpoint()["lineages"]]
        return 0

    holder = {}
    ev = Evolution(cfg, tmp_path / "i", Evaluator("{}", Counting()), should_stop=stop)
    holder["ev"] = ev
    ev.run()
    ckpt = json.loads((tmp_path / "i" / CHECKPOINT).read_text())
    hist = {(r["lineage"], r["generation"]): r for lin in ckpt["lineages"] for r in lin["history"]}
    for g in (3, 6, 9):
        for li in range(3):
            src = hist[((li - 1) % 3, g)]
            # the source's evaluated best (history max) is in the receiver after migration
            assert src["max"] in [f for _, f in seen[g][li]]
            dst = hist[(li, g)]
            assert max(f for _, f in seen[g][li]) >= max(src["max"], dst["max"]) - 1e-15
    # No migration in other generations: the receiver's population max is its own history max.
    for g in (1, 2, 4, 5):
        for li in range(3):
            assert max(f for _, f in seen[g][li]) == hist[(li, g)]["max"]


@pytest.mark.parametrize("strategy", ["noise", "islands"])
@pytest.mark.parametrize("stop_after", [1, 4, CFG.generations])
def test_interrupted_and_resumed_equals_uninterrupted(tmp_path, strategy, stop_after):
    cfg = _cfg(strategy=strategy, migration_interval=2)
    ref, ref_summary, _ = _run(tmp_path, cfg, "ref")
    n = {"calls": 0}

    def stop() -> int:
        ev = holder["ev"]
        if ev.generation == stop_after - 1 and not ev.final_complete:
            n["calls"] += 1
            return 130 if n["calls"] > 2 else 0
        return 0

    holder = {}
    ev = Evolution(cfg, tmp_path / "cut", Evaluator("{}", Counting()), should_stop=stop)
    holder["ev"] = ev
    with pytest.raises(Interrupted):
        ev.run()
    resumed = Evolution.resume(tmp_path / "cut", Evaluator("{}", Counting()))
    assert resumed.run() == {**ref_summary, "run_dir": str(tmp_path / "cut"),
                             "elapsed": resumed.summary()["elapsed"]}
    assert _state(resumed.checkpoint()) == _state(ref.checkpoint())
    for name in ("best.bt", "hall_of_fame.json", "final.json", "best.simplified.bt"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "ref" / name).read_text()
    assert _no_timing((tmp_path / "cut" / "history.csv").read_text()) == \
        _no_timing((tmp_path / "ref" / "history.csv").read_text())


@pytest.mark.parametrize("strategy", ["paper", "noise", "islands"])
def test_budget_is_never_exceeded_and_ends_the_run(tmp_path, strategy):
    cfg = _cfg(strategy=strategy, generations=1000, max_simulations=300)
    ev, summary, fn = _run(tmp_path, cfg)
    evo_sims = sum(stop - start for _, _, start, stop in fn.calls) - summary["final"]["runs"] * len(
        {e["tree"] for e in ev.final["lineages"]})
    assert evo_sims == summary["simulations"] == ev.simulations <= 300
    assert ev.simulations + cfg.worst_generation() > 300  # the next generation could have exceeded it
    assert ev.generation < cfg.generations - 1 and ev.done


@pytest.mark.parametrize("change, message", [
    ({"strategy": "islands", "lineages": 1}, "needs at least 2 lineages"),
    ({"strategy": "islands", "migrants": 10}, "--migrants 10 would replace elite"),
    ({"strategy": "bogus"}, "--strategy 'bogus'"),
    ({"max_simulations": 10}, "does not cover generation 0"),
    ({"migration_interval": 0, "strategy": "islands"}, "--migration-interval must be at least 1"),
])
def test_bad_strategy_configurations_are_refused(tmp_path, change, message):
    with pytest.raises(UsageError, match=message):
        Evolution(_cfg(**change), tmp_path, Evaluator("{}", Counting()))


@pytest.mark.parametrize("args, message", [
    (["--migrants", "2"], "--migrants is an option of --strategy islands, not of --strategy paper"),
    (["--strategy", "noise", "--migration-interval", "3"], "--migration-interval is an option of --strategy"),
    (["--strategy", "islands", "--lineages", "1"], "needs at least 2 lineages"),
    (["--max-simulations", "5"], "does not cover generation 0"),
])
def test_bad_strategy_options_are_one_line_errors(tmp_path, args, message):
    proc = kbt("evolve", "-o", str(tmp_path / "x"), "-q", *args, check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def _sargs(world, out, strategy):
    return ["evolve", "-o", str(out), "--world", str(world), "--generations", "4", "--population", "6",
            "--lineages", "2", "--final-runs", "6", "--seed", "4", "--strategy", strategy,
            *(["--migration-interval", "2"] if strategy == "islands" else [])]


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["noise", "islands"])
def test_strategies_with_the_simulator_one_and_two_workers_and_kill_resume(world, tmp_path, strategy):
    kbt(*_sargs(world, tmp_path / "w1", strategy), "-q")
    ref = state(tmp_path / "w1")
    assert ref["checkpoint"]["config"]["strategy"] == strategy
    kbt(*_sargs(world, tmp_path / "w2", strategy), "-q", "--workers", "2")
    assert state(tmp_path / "w2") == ref
    run = tmp_path / "cut"
    proc = _start(_sargs(world, run, strategy))
    _wait_for_generation(run, 1, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    kbt("evolve", "--resume", str(run), "-q", "--workers", "2")
    assert state(run) == ref


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["noise", "islands"])
def test_strategies_on_a_dask_cluster_give_the_same_run(world, tmp_path, strategy):
    kbt(*_sargs(world, tmp_path / "local", strategy), "-q")
    with _cluster(tmp_path / "dask", 2, ENV) as (address, _, _):
        kbt(*_sargs(world, tmp_path / "d", strategy), "-q", "--scheduler", address)
    assert state(tmp_path / "d") == state(tmp_path / "local")

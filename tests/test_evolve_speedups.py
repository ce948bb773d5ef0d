"""The evolution loop's speed-ups change no result (kbt/evolve/run.py, savings.py, evaluate.py).

The loop caches savings keys by text and builds them from the DEAP
individual's node, remembers texts and best.bt bodies, formats only new
history lines, skips rewriting unchanged files, writes a generation's
outputs while the next one's evaluations run, and splits each evaluation in
two halves when the evaluator has several workers.  Here the same runs go
through the loop as it is and through the loop with every speed-up replaced
by the plain computation (an uncached key from the parsed text, `text_of`,
whole evaluations, a fresh write of every file), with a fitness that obeys
the savings' facts through the *uncached* key: every file after every
generation must agree byte for byte (timing columns aside), for each
strategy, one or two workers, and a kill and resume with cold caches.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import random
import zlib
from pathlib import Path

import pytest
import test_evolve_fast

import kbt.evolve.run as run_module
import kbt.evolve.savings as savings_module
from kbt.evolve.convert import text_of, to_node
from kbt.evolve.evaluate import Evaluator, Interrupted, Task, simulate_task
from kbt.evolve.operators import Variation, breed, new_individual
from kbt.evolve.run import HISTORY_COLUMNS, Evolution, EvolveConfig, Progress
from kbt.evolve.savings import key_of, savings_key
from kbt.format import format_tree
from kbt.io import write_atomic
from kbt.parse import parse_tree

FILES = ("history.csv", "hall_of_fame.json", "best.bt", "best.simplified.bt", "final.json", "checkpoint.json")
TIMING = ("wall_time", "elapsed")


@functools.cache  # the test's own memo, independent of the one under test
def oracle_key(text: str):
    """The savings key from first principles: parse the text, no cache of kbt's."""
    return key_of(parse_tree(text))


def fitness(text, world_json, seed, start, stop):
    """Per-run, deterministic, obeying the savings' two facts through the uncached key."""
    key = oracle_key(text)
    if key is None:
        return [0.0] * (stop - start)
    return [zlib.crc32(f"{key}|{seed}|{i}".encode()) % 1000 / 1e4 + key[0].count("mf()") / 10
            for i in range(start, stop)]


class Workers(Evaluator):
    """In this process, but claiming `workers` workers (so the loop splits evaluations)."""

    def __init__(self, workers: int):
        super().__init__("{}", self._call)
        self.workers = workers
        self.calls: list[tuple[str, int, int, int]] = []

    def _call(self, text, world_json, seed, start, stop):
        self.calls.append((text, seed, start, stop))
        return fitness(text, world_json, seed, start, stop)


def plain_history_csv(ev: Evolution) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, HISTORY_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(sorted((r for lin in ev.lineages for r in lin.history), key=lambda r: (r["generation"], r["lineage"])))
    return buf.getvalue()


def plain(monkeypatch):
    """The loop with every speed-up replaced by the plain computation."""
    monkeypatch.setattr(run_module, "savings_key", lambda text, tree=None: oracle_key(text))
    monkeypatch.setattr(Evolution, "_split", lambda self, task: [task])
    monkeypatch.setattr(Evolution, "_text", lambda self, ind, node=None: text_of(ind))
    monkeypatch.setattr(Evolution, "_write", lambda self, name, text: write_atomic(self.out / name, text))
    monkeypatch.setattr(Evolution, "history_csv", plain_history_csv)
    monkeypatch.setattr(run_module, "_formatted", lambda t: format_tree(parse_tree(t)))
    monkeypatch.setattr(run_module, "_formatted_simplified",
                        lambda t: format_tree(__import__("kbt.simplify").simplify.simplify(parse_tree(t))))


def cold_caches():
    savings_module._KEYS.clear()
    run_module._formatted.cache_clear()
    run_module._formatted_simplified.cache_clear()


def files(out: Path) -> dict[str, object]:
    """Every output file, the timing columns and fields taken out."""
    got: dict[str, object] = {}
    for name in FILES:
        p = out / name
        if not p.exists():
            continue
        if name == "history.csv":
            got[name] = [{k: v for k, v in r.items() if k not in TIMING}
                         for r in csv.DictReader(io.StringIO(p.read_text()))]
        elif name == "checkpoint.json":
            d = json.loads(p.read_text())
            d.pop("elapsed")
            for lin in d["lineages"]:
                for r in lin["history"]:
                    for k in TIMING:
                        r.pop(k)
            got[name] = d
        else:
            got[name] = p.read_bytes()
    return got


class Snapshots(Progress):
    """The files on disk when each generation is reported."""

    def __init__(self, out: Path):
        self.out = out
        self.seen: list[dict] = []

        self.evaluated_events: list[list[tuple[int, int]]] = [[]]

    def evaluated(self, done, total):
        self.evaluated_events[-1].append((done, total))

    def generation(self, generation, best, mean, evaluations):
        self.seen.append(files(self.out))
        self.evaluated_events.append([])


out = test_evolve_fast.out  # the fixture: a fresh output folder, in memory where possible

CFG = EvolveConfig(generations=7, population=12, lineages=2, final_runs=6, seed=3, hof_size=4,
                   world={"runs": 4}, command="test", migration_interval=2)


def cfg_of(**change) -> EvolveConfig:
    return EvolveConfig(**{**CFG.__dict__, **change})


def run(cfg, out, evaluator, stop=None):
    snaps = Snapshots(out)
    Evolution(cfg, out, evaluator, snaps, stop).run()
    # Progress counts whole evaluations, however many tasks they were split into.
    rows = files(out)["history.csv"]
    for g, events in enumerate(snaps.evaluated_events[:cfg.generations]):
        n = sum(int(r["evaluations"]) for r in rows if int(r["generation"]) == g)
        assert events == sorted(events) and {t for _, t in events} <= {n}
        assert events[-1] == (n, n) if events else n == 0
    return snaps.seen, files(out)


@pytest.mark.parametrize("strategy", ["paper", "noise", "islands"])
@pytest.mark.parametrize("workers", [1, 2])
def test_the_speedups_change_no_file_after_any_generation(out, monkeypatch, strategy, workers):
    cfg = cfg_of(strategy=strategy)
    cold_caches()
    fast = Workers(workers)
    got = run(cfg, out / "fast", fast)
    with monkeypatch.context() as m:
        plain(m)
        whole = Workers(1)
        want = run(cfg, out / "plain", whole)
    assert got == want
    rows = want[1]["history.csv"]
    assert sum(int(r["merged"]) for r in rows) > 0 and sum(int(r["static"]) for r in rows) > 0
    # Two workers: every evaluation ran as its two halves, and only those.
    halves = {(0, 2), (2, 4)} if workers == 2 else {(0, 4)}
    evolution_calls = [c for c in fast.calls if c[1] != run_module.seed_for(cfg.seed, run_module.FINAL_STREAM)]
    assert {c[2:] for c in evolution_calls} == halves
    assert len(evolution_calls) == len(halves) * sum(int(r["evaluations"]) for r in rows)


@pytest.mark.parametrize("strategy", ["paper", "islands"])
@pytest.mark.parametrize("stop_at", [3, 17, 40, 75])
def test_killed_and_resumed_with_cold_caches_equals_the_plain_run(out, monkeypatch, strategy, stop_at):
    cfg = cfg_of(strategy=strategy)
    with monkeypatch.context() as m:
        plain(m)
        want = run(cfg, out / "plain", Workers(1))[1]
    calls = {"n": 0}

    def stop():
        calls["n"] += 1
        return 143 if calls["n"] >= stop_at else 0

    cold_caches()
    with pytest.raises(Interrupted):
        Evolution(cfg, out / "fast", Workers(2), should_stop=stop).run()
    cold_caches()
    Evolution.resume(out / "fast", Workers(2)).run()
    assert files(out / "fast") == want


def test_savings_keys_from_nodes_and_through_the_cache_are_the_uncached_keys(monkeypatch):
    monkeypatch.setattr(savings_module, "KEYS_CACHED", 50)
    cold_caches()
    random.seed(8)
    v = Variation()
    pop = [new_individual(v) for _ in range(25)]
    seen = []
    for _ in range(8):
        for ind in pop:
            ind.fitness.values = (random.random(),)
        pop = breed(pop, v)
        seen += pop
    texts = [text_of(ind) for ind in seen]
    assert len(set(texts)) > 100
    for ind, text in zip(seen, texts):
        assert to_node(ind) == parse_tree(text)  # what lets evolve pass the node for the text
        assert savings_key(text, to_node(ind)) == oracle_key(text)
    assert len(savings_module._KEYS) == 50
    for text in reversed(texts):  # the recent ones from the cache, the old ones recomputed
        assert savings_key(text) == oracle_key(text)
    cold_caches()


@pytest.mark.parametrize("world, sims, parts", [
    ({}, 10, [(0, 5), (5, 10)]),
    ({"runs": 7}, 7, [(0, 3), (3, 7)]),  # (or 4: the cut nearest the middle, the first of two)
    ({"runs": 1}, 1, [(0, 1)]),
    ({"physics": "pymunk"}, 10, [(0, 10)]),  # one pymunk batch of 10: simulated whole, never cut
    ({"physics": "pymunk", "batch": 4}, 10, [(0, 4), (4, 10)]),
    ({"physics": "pymunk", "batch": 3, "runs": 12}, 12, [(0, 6), (6, 12)]),
])
def test_an_evaluation_is_cut_where_the_simulator_allows(out, world, sims, parts):
    ev = Evolution(cfg_of(world=world, final_runs=0), out, Workers(2))
    assert ev.config.sims == sims
    assert [(t.start, t.stop) for t in ev._split(Task("mf()", 1, 0, sims))] == parts
    alone = Evolution(cfg_of(world=world, final_runs=0), out, Workers(1))
    assert alone._split(Task("mf()", 1, 0, sims)) == [Task("mf()", 1, 0, sims)]


def test_the_halves_of_an_evaluation_are_the_simulators_runs():
    """The real simulator: the two halves' per-run fitness, concatenated, are the whole task's."""
    world = json.dumps({"test_length": 20.0, "runs": 6}, sort_keys=True)
    text = "seqm2(probm2(0.4, mf(), ml()), selm2(ifltcon(1, 0.5), mr()))"
    assert simulate_task(text, world, 9, 0, 3) + simulate_task(text, world, 9, 3, 6) == \
        simulate_task(text, world, 9, 0, 6)

"""The evolution loop (kbt/evolve/run.py) on tiny runs, against independent recomputations.

Fast on purpose: mutation testing (scripts/mutation.py evolve_run) runs these
tests once per mutant, so every run here is a few generations of a handful
of individuals with a cheap deterministic fitness, written to /dev/shm when
it exists (fsync there is free).  What is checked is exact, and recomputed
from first principles rather than copied from the code under test:

- every history.csv row from the generation's population (recorded after
  each generation) and the fitness function's calls;
- every newly evaluated individual's fitness from the fitness function;
- the hall of fame, the best individual, best.bt's header, final.json and
  the summary from the recorded populations;
- the savings counters from `savings_key` (an oracle input here);
- kill and resume (before the first generation, in the middle of one, in
  the final re-evaluation) gives the same files as the uninterrupted run;
- exact one-line option errors, on and around each limit;
- `--max-simulations` on and around the generation it allows;
- the strategies: noise re-evaluation, islands migration slot by slot.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import random
import shutil
import statistics
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

import kbt.evolve.run as run_module
from kbt.errors import KbtError, UsageError
from kbt.evolve.convert import text_of
from kbt.evolve.evaluate import Evaluator, Interrupted
from kbt.evolve.operators import Variation, new_individual
from kbt.evolve.run import Evolution, EvolveConfig, Progress, header_safe, seed_for
from kbt.evolve.savings import savings_key
from kbt.format import format_tree
from kbt.nodes import tree_bytes, walk
from kbt.parse import parse_tree

# The checkpoint's streams, as the module docstring of kbt/evolve/run.py defines them.
LINEAGE, EVAL, FINAL = 0, 1, 2
COLUMNS = ["lineage", "generation", "max", "mean", "median", "min", "nodes_mean", "nodes_max", "bytes_mean",
           "depth_max", "evaluations", "cached", "static", "merged", "simulations", "saved", "wall_time",
           "elapsed"]
TIMING = ("wall_time", "elapsed")
FILES = ("history.csv", "hall_of_fame.json", "best.bt", "best.simplified.bt", "final.json", "checkpoint.json")


def fitness(text: str, world_json: str, seed: int, start: int, stop: int) -> list[float]:
    """Cheap, deterministic, different for every (tree, seed, run)."""
    base = text.count("mf()") / (1 + len(text) / 40)
    return [base + zlib.crc32(f"{text}|{seed}|{i}".encode()) % 1000 / 1e4 for i in range(start, stop)]


def mean(runs) -> float:
    return float(np.mean(runs))


class Calls:
    def __init__(self, fn=fitness):
        self.fn = fn
        self.calls: list[tuple[str, int, int, int]] = []

    def __call__(self, text, world_json, seed, start, stop):
        assert world_json == "WORLD"
        self.calls.append((text, seed, start, stop))
        return self.fn(text, world_json, seed, start, stop)


TINY = EvolveConfig(generations=3, population=5, lineages=2, final_runs=3, seed=5, hof_size=4,
                    variation=Variation(elite=1), world={"runs": 2, "batch": 2}, command="kbt evolve --tiny",
                    savings=False)


def cfg_of(**change) -> EvolveConfig:
    return EvolveConfig(**{**TINY.__dict__, **change})


@pytest.fixture
def out():
    """A fresh output folder, in memory where possible."""
    base = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
    d = Path(tempfile.mkdtemp(prefix="kbt-evolve-fast-", dir=base))
    yield d
    shutil.rmtree(d, ignore_errors=True)


class Recorder(Progress):
    """Records the state after every generation and everything the loop reports."""

    def __init__(self):
        self.ev: Evolution | None = None
        self.snaps: list[dict] = []
        self.best_bt: list[str] = []
        self.events: list[tuple] = []

    def begin(self, generations, done, lineages):
        self.events.append(("begin", generations, done, lineages))

    def evaluated(self, done, total):
        self.events.append(("evaluated", done, total))

    def generation(self, generation, best, mean, evaluations):
        self.events.append(("generation", generation, best, mean, evaluations))
        self.snaps.append(json.loads(json.dumps(self.ev.checkpoint())))
        self.best_bt.append((self.ev.out / "best.bt").read_text())

    def final(self, done, total):
        self.events.append(("final", done, total))


def record(cfg: EvolveConfig, out: Path, fn=fitness, stop=None):
    rec, calls = Recorder(), Calls(fn)
    ev = Evolution(cfg, out, Evaluator("WORLD", calls), progress=rec, should_stop=stop)
    rec.ev = ev
    summary = ev.run()
    return ev, summary, rec, calls


@functools.cache
def tree_stats(text: str) -> tuple[int, int, int]:
    """(nodes, bytes, depth) of a tree, from kbt's own tree (not DEAP's)."""
    tree = parse_tree(text)
    return sum(1 for _ in walk(tree)), tree_bytes(tree), depth(tree)


def nodes(text: str) -> int:
    return tree_stats(text)[0]


def depth(node) -> int:
    return 1 + max((depth(c) for c in node.children), default=0)


def expected_rows(cfg: EvolveConfig, snaps: list[dict], savings: bool = False) -> list[dict]:
    """history.csv's rows from the populations after each generation (paper and noise strategies)."""
    rows = []
    for g, snap in enumerate(snaps):
        for li, lin in enumerate(snap["lineages"]):
            pop = lin["population"]
            need = [p["tree"] for p in pop if cfg.strategy == "noise" or p["born"] == g]
            unique = list(dict.fromkeys(need))
            static = merged = 0
            keys = set()
            if savings:
                for t in unique:
                    k = savings_key(t)
                    if k is None:
                        static += 1
                    elif k in keys:
                        merged += 1
                    keys.add(k)
                sims = len(unique) - static - merged
            else:
                sims = len(unique)
            fits = [p["fitness"] for p in pop]
            rows.append({
                "lineage": li, "generation": g, "max": max(fits), "mean": statistics.fmean(fits),
                "median": statistics.median(fits), "min": min(fits),
                "nodes_mean": statistics.fmean(nodes(p["tree"]) for p in pop),
                "nodes_max": max(nodes(p["tree"]) for p in pop),
                "bytes_mean": statistics.fmean(tree_stats(p["tree"])[1] for p in pop),
                "depth_max": max(tree_stats(p["tree"])[2] for p in pop),
                "evaluations": sims, "cached": len(need) - len(unique), "static": static, "merged": merged,
                "simulations": sims * cfg.sims, "saved": (static + merged) * cfg.sims})
    rows.sort(key=lambda r: (r["generation"], r["lineage"]))
    return rows


def read_history(path: Path) -> list[dict]:
    text = path.read_text()
    assert text.splitlines()[0] == ",".join(COLUMNS)
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        assert list(r) == COLUMNS
        out.append({k: (int(v) if k in ("lineage", "generation", "nodes_max", "depth_max", "evaluations",
                                         "cached", "static", "merged", "simulations", "saved") else float(v))
                    for k, v in r.items() if k not in TIMING})
    return out


def best_of(lineages: list[dict]) -> tuple[int, dict]:
    """(lineage, individual) of the fittest individual; ties: lowest lineage, then position."""
    best = None
    for li, lin in enumerate(lineages):
        for p in lin["population"]:
            if best is None or p["fitness"] > best[1]["fitness"]:
                best = (li, p)
    return best


def lineage_best(lin: dict) -> dict:
    best = None
    for p in lin["population"]:
        if best is None or p["fitness"] > best["fitness"]:
            best = p
    return best


# ---------------------------------------------------------------------------- one paper run


@pytest.fixture
def paper(out):
    """A tiny paper run, made afresh for each test: mutation testing runs only the tests that reach
    the mutated function, and a run shared by a module fixture reaches it in the first test alone."""
    t0 = time.perf_counter()
    ev, summary, rec, calls = record(TINY, out / "run")
    ev.wall = time.perf_counter() - t0
    return ev, summary, rec, calls, out / "run"


def test_every_new_individual_has_the_fitness_of_its_lineages_generation_seed(paper):
    ev, _, rec, calls, _ = paper
    cfg = TINY
    assert len(rec.snaps) == cfg.generations
    evo_calls = calls.calls[: sum(1 for c in calls.calls if (c[2], c[3]) == (0, 2) and c[1] != seed_for(
        cfg.seed, FINAL))]
    expect_calls = []
    for g, snap in enumerate(rec.snaps):
        assert snap["generation"] == g and len(snap["lineages"]) == cfg.lineages
        for li, lin in enumerate(snap["lineages"]):
            seed = seed_for(cfg.seed, EVAL, li, g)
            pop = lin["population"]
            assert len(pop) == cfg.population and lin["index"] == li
            new = [p for p in pop if p["born"] == g]
            assert len(new) == (cfg.population if g == 0 else cfg.population - cfg.variation.elite)
            for p in new:
                assert p["fitness"] == mean(fitness(p["tree"], "", seed, 0, cfg.sims))
            expect_calls += [(t, seed, 0, cfg.sims) for t in dict.fromkeys(p["tree"] for p in new)]
            if g:
                # the elite pass with the fitness they were first given
                before = {(p["tree"], p["fitness"], p["born"]) for p in rec.snaps[g - 1]["lineages"][li]["population"]}
                for p in pop:
                    if p["born"] < g:
                        assert (p["tree"], p["fitness"], p["born"]) in before
    assert evo_calls == expect_calls
    assert ev.evaluations == len(expect_calls)
    # generation 0 of lineage L: the first draws of its own stream seed_for(S, LINEAGE, L)
    for li in range(cfg.lineages):
        random.seed(seed_for(cfg.seed, LINEAGE, li))
        want = [text_of(new_individual(cfg.variation)) for _ in range(cfg.population)]
        assert [p["tree"] for p in rec.snaps[0]["lineages"][li]["population"]] == want
    # some generation had a duplicate offspring, so `cached` is really tested
    assert any(r["cached"] for r in expected_rows(cfg, rec.snaps))


def test_history_csv_is_the_populations_statistics(paper):
    ev, _, rec, _, run = paper
    want = expected_rows(TINY, rec.snaps)
    assert read_history(run / "history.csv") == want
    # the checkpoint's per-lineage history holds the same rows, with timings that only grow
    ckpt = json.loads((run / "checkpoint.json").read_text())
    rows = sorted((r for lin in ckpt["lineages"] for r in lin["history"]),
                  key=lambda r: (r["generation"], r["lineage"]))
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in rows] == want
    for lin in ckpt["lineages"]:
        assert [r["generation"] for r in lin["history"]] == list(range(TINY.generations))
        el = [r["elapsed"] for r in lin["history"]]
        assert el == sorted(el) and all(r["wall_time"] >= 0 for r in lin["history"])
        assert all(r["elapsed"] == round(r["elapsed"], 3) and r["wall_time"] == round(r["wall_time"], 3)
                   for r in lin["history"])
        assert all(type(r["elapsed"]) is float and type(r["wall_time"]) is float for r in lin["history"])
    # rounded to ms, not to 10 ms (all twelve on a multiple of 10 ms: chance 1e-12)
    assert any(r[k] != round(r[k], 2) for lin in ckpt["lineages"] for r in lin["history"] for k in TIMING)
    # elapsed counts evolution and the final re-evaluation, and no more than the run took
    assert max(el) - 0.0005 <= ev.elapsed <= ev.wall and ckpt["elapsed"] == ev.elapsed


def test_hall_of_fame_keeps_each_trees_first_fitness_best_first(paper):
    _, _, rec, _, run = paper
    hof: list[dict] = []
    for g, snap in enumerate(rec.snaps):
        seen = {b["tree"] for b in hof}
        for li, lin in enumerate(snap["lineages"]):
            for p in lin["population"]:
                if p["born"] == g and p["tree"] not in seen:
                    seen.add(p["tree"])
                    hof.append({"tree": p["tree"], "fitness": p["fitness"], "lineage": li, "generation": g})
        hof = sorted(hof, key=lambda b: -b["fitness"])[: TINY.hof_size]
        assert snap["hall_of_fame"] == hof
    assert json.loads((run / "hall_of_fame.json").read_text()) == hof and len(hof) == TINY.hof_size


def test_final_reevaluation_of_every_lineages_best(paper):
    _ev, summary, rec, calls, run = paper
    last = rec.snaps[-1]["lineages"]
    seed = seed_for(TINY.seed, FINAL)
    entries, final_calls, known = [], [], {}
    for li, lin in enumerate(last):
        b = lineage_best(lin)
        if b["tree"] not in known:
            final_calls += [(b["tree"], seed, 0, 2), (b["tree"], seed, 2, 3)]
            known[b["tree"]] = fitness(b["tree"], "", seed, 0, 3)
        values = known[b["tree"]]
        entries.append({"lineage": li, "tree": b["tree"], "generation": b["born"],
                        "evolution_fitness": b["fitness"], "seed": seed, "runs": 3, "mean": mean(values),
                        "std": statistics.pstdev(values), "sem": statistics.stdev(values) / math.sqrt(3),
                        "fitness": values})
    assert calls.calls[len(calls.calls) - len(final_calls):] == final_calls
    bl, _ = best_of(last)
    want = {**entries[bl], "lineages": entries}
    assert json.loads((run / "final.json").read_text()) == want
    ckpt = json.loads((run / "checkpoint.json").read_text())
    assert ckpt["final"] == want
    assert summary["final"] == {k: want[k] for k in ("mean", "std", "sem", "runs", "seed")}
    assert summary["final_lineages"] == [
        {k: e[k] for k in ("lineage", "tree", "evolution_fitness", "generation", "mean", "std", "sem")}
        for e in entries]
    # what the loop reported while re-evaluating: per lineage, tasks done of its tasks
    finals = [e for e in rec.events if e[0] == "final"]
    assert finals == [("final", 1, 2), ("final", 2, 2)] * (len(final_calls) // 2)


def test_summary_and_progress_reports(paper):
    ev, summary, rec, _calls, run = paper
    last = rec.snaps[-1]
    bl, bp = best_of(last["lineages"])
    rows = expected_rows(TINY, rec.snaps)
    assert {k: v for k, v in summary.items() if k not in ("final", "final_lineages")} == {
        "run_dir": str(run), "generations": 3, "lineages": 2, "strategy": "paper",
        "best": {"tree": bp["tree"], "fitness": bp["fitness"], "lineage": bl, "generation": bp["born"]},
        "evaluations": sum(r["evaluations"] for r in rows), "simulations": sum(r["simulations"] for r in rows),
        "saved": 0, "elapsed": round(ev.elapsed, 3)}
    assert summary["simulations"] == ev.simulations
    # begin, then per generation every task reported done, then the generation itself
    ev_ = [e for e in rec.events if e[0] != "final"]
    assert ev_[0] == ("begin", 3, 0, 2)
    i = 1
    for g, snap in enumerate(rec.snaps):
        n = sum(r["evaluations"] for r in rows if r["generation"] == g)
        assert ev_[i:i + n] == [("evaluated", k, n) for k in range(1, n + 1)]
        fits = [p["fitness"] for lin in snap["lineages"] for p in lin["population"]]
        assert ev_[i + n] == ("generation", g, max(fits), statistics.fmean(fits), n)
        i += n + 1
    assert i == len(ev_)


def test_best_bt_header_and_body(paper):
    _ev, _, rec, _, run = paper
    # after each generation: the fittest so far, and which generation the run is at
    for g, (snap, text) in enumerate(zip(rec.snaps, rec.best_bt)):
        bl, bp = best_of(snap["lineages"])
        what = "fittest individual" if g == 2 else "fittest individual so far"
        head = [f"# kbt evolve: {what}, lineage {bl}, generation {bp['born']}",
                f"# fitness {bp['fitness']:.6g} (mean of 2 simulations during evolution)",
                f"# seed {TINY.seed}, strategy paper, {g + 1} of 3 generations, 2 lineage(s)",
                "# command: kbt evolve --tiny"]
        if g < 2:
            assert text == "\n".join(head) + "\n" + format_tree(parse_tree(bp["tree"]))
    final = json.loads((run / "final.json").read_text())
    bl, bp = best_of(rec.snaps[-1]["lineages"])
    assert final["tree"] == bp["tree"]
    head.insert(2, f"# re-evaluated: {final['mean']:.6g} mean over 3 simulations (sd {final['std']:.3g})")
    assert (run / "best.bt").read_text() == "\n".join(head) + "\n" + format_tree(parse_tree(bp["tree"]))
    from kbt.simplify import simplify

    head[0] = head[0].replace("fittest individual", "fittest individual, simplified by kbt simplify")
    assert (run / "best.simplified.bt").read_text() == \
        "\n".join(head) + "\n" + format_tree(simplify(parse_tree(bp["tree"])))


def test_checkpoint_round_trip(paper, out):
    ev, summary, rec, _, run = paper
    text = (run / "checkpoint.json").read_text()
    ckpt = json.loads(text)
    assert text == json.dumps(ckpt, indent=1) + "\n"  # the file format: indented one space
    assert ckpt == rec.snaps[-1] | {"final": ckpt["final"], "elapsed": ckpt["elapsed"]}
    assert {k: ckpt[k] for k in ("format", "version", "generation", "evaluations")} == {
        "format": "kbt-evolve-checkpoint", "version": 1, "generation": 2, "evaluations": ev.evaluations}
    assert ckpt["config"] == TINY.to_dict() and EvolveConfig.from_dict(ckpt["config"]) == TINY
    assert ckpt["config"]["variation"] == {f: getattr(TINY.variation, f) for f in Variation.__dataclass_fields__}
    assert all("evals" not in p for lin in ckpt["lineages"] for p in lin["population"])  # paper: no evals
    # Resuming reloads every field exactly; the random states too.
    shutil.copytree(run, out / "copy")
    again = Evolution.resume(out / "copy", Evaluator("WORLD", Calls()))
    assert again.checkpoint() == ckpt | {"config": ckpt["config"]}
    assert again.generation == 2 and again.evaluations == ev.evaluations and again.elapsed == ev.elapsed
    for a, b in zip(again.lineages, ev.lineages):
        assert a.rng == b.rng and isinstance(a.rng[1], tuple) and a.index == b.index
        assert [ind.evals for ind in a.population] == [[ind.fitness.values[0]] for ind in b.population]
        assert [ind.born for ind in a.population] == [ind.born for ind in b.population]
    assert again.hall_of_fame == ev.hall_of_fame and again.final == ev.final
    calls = Calls()
    again = Evolution.resume(out / "copy", Evaluator("WORLD", calls))
    assert again.run() == summary | {"run_dir": str(out / "copy")} and calls.calls == []


# ---------------------------------------------------------------------------- kill and resume


def same_files(a: Path, b: Path) -> None:
    for name in FILES:
        ta, tb = (a / name).read_text(), (b / name).read_text()
        if name == "history.csv":
            cut = [COLUMNS.index(c) for c in TIMING]
            ta, tb = ([[v for i, v in enumerate(r.split(",")) if i not in cut] for r in t.splitlines()]
                      for t in (ta, tb))
        elif name == "checkpoint.json":
            ta, tb = json.loads(ta), json.loads(tb)
            for c in (ta, tb):
                del c["elapsed"]
                for lin in c["lineages"]:
                    for r in lin["history"]:
                        for k in TIMING:
                            del r[k]
        assert ta == tb, name


@pytest.mark.parametrize("when", ["start", "generation 0", "mid generation 1", "final"])
def test_killed_and_resumed_gives_the_same_files(paper, out, when):
    *_, ref = paper
    n = {"stops": 0}
    holder: dict = {}

    def stop() -> int:
        ev = holder["ev"]
        if when == "start":
            return 143
        if when == "generation 0" and ev.generation == 0:
            return 143
        if when == "mid generation 1" and ev.generation == 0:
            n["stops"] += 1
            return 143 if n["stops"] > 4 else 0  # loop, 2 lineages bred, the first task run, then stop
        if when == "final" and ev.final is not None and len(ev.final["lineages"]) == 1:
            return 143
        return 0

    cut = out / "cut"
    calls = Calls()
    ev = Evolution(TINY, cut, Evaluator("WORLD", calls), should_stop=stop)
    holder["ev"] = ev
    with pytest.raises(Interrupted) as info:
        ev.run()
    ckpt = json.loads((cut / "checkpoint.json").read_text())
    g = {"start": -1, "generation 0": 0, "mid generation 1": 0, "final": 2}[when]
    assert ckpt["generation"] == g
    where = {-1: "before the first generation was complete", 0: "after generation 0",
             2: "during the final re-evaluation"}[g]
    assert str(info.value) == f"kbt evolve: interrupted {where}; the checkpoint in {cut} is intact; " \
                              f"continue with: kbt evolve --resume {cut}"
    assert info.value.exit_code == 143
    if when == "start":
        assert ckpt["lineages"] == [] and ckpt["final"] is None and calls.calls == []
        assert sorted(os.listdir(cut)) == ["checkpoint.json"]
    if when == "mid generation 1":
        assert len(calls.calls) == ckpt["evaluations"] + 1
    if when == "final":
        assert len(ckpt["final"]["lineages"]) == 1 and "tree" not in ckpt["final"]
    more, rec, polls = Calls(), Recorder(), []
    resumed = Evolution.resume(cut, Evaluator("WORLD", more), rec, lambda: polls.append(1) or 0)
    rec.ev = resumed
    resumed.run()
    same_files(cut, ref)
    assert rec.events[0] == ("begin", 3, g + 1, 2) and len(polls) >= 1
    if when == "final":
        # lineage 0's final result was kept: only lineage 1's best is simulated, unless it is the same tree
        t0, t1 = (e["tree"] for e in json.loads((ref / "final.json").read_text())["lineages"])
        seed = seed_for(TINY.seed, FINAL)
        assert more.calls == ([] if t1 == t0 else [(t1, seed, 0, 2), (t1, seed, 2, 3)])
        assert resumed.evaluations == ckpt["evaluations"]


def test_interrupted_in_the_final_reevaluation_of_a_one_generation_run(out):
    ev = Evolution(cfg_of(generations=1), out, Evaluator("WORLD", Calls()),
                   should_stop=lambda: 2 if ev.final is not None else 0)
    with pytest.raises(Interrupted) as info:
        ev.run()
    assert str(info.value).startswith("kbt evolve: interrupted during the final re-evaluation; ")
    assert info.value.exit_code == 2


def test_an_interrupting_evaluator_and_the_resume_command(out):
    class Stops(Evaluator):
        def map(self, tasks, should_stop, on_result):
            raise Interrupted("evaluator's own words", 99)

    ev = Evolution(TINY, out, Stops("WORLD", Calls()))
    ev.resume_command = "kbt evolve --resume somewhere --workers 2"
    with pytest.raises(Interrupted) as info:
        ev.run()
    # the loop's message and its should_stop()'s code (none: 130), never the evaluator's
    assert str(info.value) == ("kbt evolve: interrupted before the first generation was complete; the "
                               f"checkpoint in {out} is intact; continue with: kbt evolve --resume "
                               "somewhere --workers 2")
    assert info.value.exit_code == 130


# ---------------------------------------------------------------------------- strategies and savings


def test_noise_reevaluates_everyone_with_each_generations_seed(out):
    cfg = cfg_of(strategy="noise", generations=3)
    _ev, summary, rec, _calls = record(cfg, out)
    for g, snap in enumerate(rec.snaps):
        for li, lin in enumerate(snap["lineages"]):
            for p in lin["population"]:
                evals = [mean(fitness(p["tree"], "", seed_for(TINY.seed, EVAL, li, h), 0, 2)) for h in range(p["born"], g + 1)]
                assert p["evals"] == evals
                assert p["fitness"] == (statistics.fmean(evals) if len(evals) > 1 else evals[0])
    assert any(len(p["evals"]) > 1 for lin in rec.snaps[-1]["lineages"] for p in lin["population"])
    assert read_history(out / "history.csv") == expected_rows(cfg, rec.snaps)
    head = (out / "best.bt").read_text().splitlines()[1]
    _bl, bp = best_of(rec.snaps[-1]["lineages"])
    assert head == (f"# fitness {bp['fitness']:.6g} (mean of 2-simulation evaluations during evolution, "
                    "averaged over every evaluation)")
    # a resumed noise run reloads each individual's evaluations
    again = Evolution.resume(out, Evaluator("WORLD", Calls()))
    assert [[ind.evals for ind in lin.population] for lin in again.lineages] == \
           [[p["evals"] for p in lin["population"]] for lin in rec.snaps[-1]["lineages"]]
    assert summary["strategy"] == "noise"


def test_islands_migrate_the_best_into_the_next_lineages_worst_slots(out, monkeypatch):
    import kbt.evolve.run as run_module

    seen = []
    real = run_module._migrate

    def watched(pops, k):
        before = [[(run_module.text_of(i), i.fitness.values[0]) for i in pop] for pop in pops]
        real(pops, k)
        seen.append((before, [[(run_module.text_of(i), i.fitness.values[0]) for i in pop] for pop in pops], k))

    monkeypatch.setattr(run_module, "_migrate", watched)
    cfg = cfg_of(strategy="islands", lineages=3, generations=5, migration_interval=2, migrants=2)
    _ev, _, rec, _ = record(cfg, out)
    assert len(seen) == 2  # generations 2 and 4
    for n, (before, after, k) in enumerate(seen):
        g = 2 * (n + 1)
        assert k == 2
        for li in range(3):
            src = before[li - 1]
            best = sorted(range(5), key=lambda j: -src[j][1])[:2]  # best first, ties by position
            worst = sorted(sorted(range(5), key=lambda j: -before[li][j][1])[::-1][:2])
            want = list(before[li])
            for j, b in zip(worst, best):
                want[j] = src[b]
            assert after[li] == want
        # the populations saved for generation g are the ones after migration
        assert [[(p["tree"], p["fitness"]) for p in lin["population"]] for lin in rec.snaps[g]["lineages"]] == after
        # history describes the population before migration
        for li in range(3):
            row = next(r for r in rec.snaps[g]["lineages"][li]["history"] if r["generation"] == g)
            assert row["max"] == max(f for _, f in before[li]) and row["min"] == min(f for _, f in before[li])


def test_savings_counters_and_shared_fitness(out):
    cfg = cfg_of(savings=True, generations=2, population=8, seed=3)
    ev, summary, rec, calls = record(cfg, out)
    rows = expected_rows(cfg, rec.snaps, savings=True)
    assert read_history(out / "history.csv") == rows
    assert sum(r["static"] for r in rows) > 0 and sum(r["merged"] for r in rows) > 0
    assert summary["saved"] == sum(r["saved"] for r in rows) and summary["simulations"] == ev.simulations
    for g, snap in enumerate(rec.snaps):
        for li, lin in enumerate(snap["lineages"]):
            seed = seed_for(3, EVAL, li, g)
            rep: dict = {}
            for p in lin["population"]:
                if p["born"] != g:
                    continue
                k = savings_key(p["tree"])
                if k is None:
                    assert p["fitness"] == 0.0
                else:
                    rep.setdefault(k, p["tree"])
                    assert p["fitness"] == mean(fitness(rep[k], "", seed, 0, 2))
            assert sorted(t for t, s, a, b in calls.calls if s == seed) == sorted(rep.values())


def test_without_a_motionless_world_trees_that_never_move_are_simulated(out):
    cfg = cfg_of(savings=True, generations=1, population=8, seed=3, world={"runs": 2, "batch": 2,
                                                                           "grid_spacing": 0.02})
    _ev, _summary, rec, _calls = record(cfg, out)
    rows = expected_rows(cfg, rec.snaps, savings=True)
    got = read_history(out / "history.csv")
    assert all(r["static"] == 0 for r in got)
    statics = sum(r["static"] for r in rows)
    assert statics > 0
    assert [r["evaluations"] for r in got] == [r["evaluations"] + r["static"] for r in rows]


# ---------------------------------------------------------------------------- budgets


def test_max_simulations_stops_exactly_where_the_next_generation_could_exceed_it(out):
    free = record(cfg_of(generations=4, final_runs=0), out / "free")[0]
    cum = []
    for g in range(4):
        cum.append(sum(r["simulations"] for lin in free.lineages for r in lin.history if r["generation"] <= g))
    worst = 2 * (5 - 1) * 2
    assert cfg_of().worst_generation() == worst and cfg_of(strategy="noise").worst_generation() == 2 * 5 * 2
    # generation 0 alone: the smallest budget allowed
    for budget, last in ((2 * 5 * 2, 0), (cum[0] + worst - 1, 0), (cum[0] + worst, 1),
                         (cum[1] + worst, 2), (cum[2] + worst, 3), (10 ** 6, 3)):
        ev, _summary, _, calls = record(cfg_of(generations=4, final_runs=0, max_simulations=budget),
                                       out / f"b{budget}")
        assert ev.generation == min(last, 3) and ev.done, (budget, last)
        assert sum(b - a for _, _, a, b in calls.calls) == ev.simulations == cum[ev.generation] <= budget
    # a generation 0 that was all distinct trees makes the budget cum[0] + worst - 1 meaningful
    assert cum[0] == 2 * 5 * 2


# ---------------------------------------------------------------------------- options


def test_configuration_at_every_lower_limit_is_accepted():
    v = Variation(elite=0, tournament=1, init_min_depth=1, init_max_depth=1, subtree_min_depth=1,
                  subtree_max_depth=1, max_depth=1, crossover=0.0, mut_subtree=1.0, mut_shrink=0.0, mut_node=1.0,
                  mut_ephemeral=0.0)
    EvolveConfig(generations=1, population=2, lineages=1, final_runs=0, seed=0, hof_size=1, variation=v,
                 migration_interval=1, migrants=1, max_simulations=0).check()
    EvolveConfig(population=4, variation=Variation(elite=3)).check()  # one offspring
    EvolveConfig(lineages=2, strategy="islands", population=4, migrants=1, variation=Variation(elite=3)).check()
    EvolveConfig(lineages=2, population=3, world={"runs": 2}, max_simulations=12, variation=Variation(elite=1)).check()
    EvolveConfig(variation=Variation(init_max_depth=7, subtree_max_depth=7, max_depth=7)).check()


@pytest.mark.parametrize("change, message", [
    ({"generations": 0}, "--generations must be at least 1, got 0"),
    ({"population": 1, "variation": Variation(elite=0)}, "--population must be at least 2, got 1"),
    ({"lineages": 0}, "--lineages must be at least 1, got 0"),
    ({"final_runs": -1}, "--final-runs must be at least 0, got -1"),
    ({"seed": -1}, "--seed must be at least 0, got -1"),
    ({"hof_size": 0}, "--hof-size must be at least 1, got 0"),
    ({"variation": Variation(elite=-1)}, "--elite must be at least 0, got -1"),
    ({"variation": Variation(tournament=0)}, "--tournament must be at least 1, got 0"),
    ({"variation": Variation(max_depth=0, init_min_depth=0, init_max_depth=0, subtree_min_depth=0,
                             subtree_max_depth=0)},
     ("--max-depth must be at least 1, got 0; --init-min-depth must be at least 1, got 0; "
     "--subtree-min-depth must be at least 1, got 0")),
    ({"migration_interval": 0}, "--migration-interval must be at least 1, got 0"),
    ({"migrants": 0}, "--migrants must be at least 1, got 0"),
    ({"max_simulations": -1}, ("--max-simulations must be at least 0, got -1; "
                              "--max-simulations -1 does not cover generation 0 (20 simulations)")),
    ({"population": 3, "variation": Variation(elite=3)}, "--elite 3 leaves no offspring in a population of 3"),
    ({"variation": Variation(crossover=1.01)}, "--crossover is a probability in 0..1, got 1.01"),
    ({"variation": Variation(mut_subtree=-0.01)}, "--mut-subtree is a probability in 0..1, got -0.01"),
    ({"variation": Variation(mut_shrink=2.0)}, "--mut-shrink is a probability in 0..1, got 2.0"),
    ({"variation": Variation(mut_node=-1.0)}, "--mut-node is a probability in 0..1, got -1.0"),
    ({"variation": Variation(mut_ephemeral=1.5)}, "--mut-ephemeral is a probability in 0..1, got 1.5"),
    ({"variation": Variation(init_min_depth=4, init_max_depth=3)}, "--init-max-depth 3 is below --init-min-depth 4"),
    ({"variation": Variation(subtree_min_depth=3, subtree_max_depth=2)},
     "--subtree-max-depth 2 is below --subtree-min-depth 3"),
    ({"variation": Variation(max_depth=6, init_max_depth=7)}, "--init-max-depth 7 exceeds --max-depth 6"),
    ({"variation": Variation(max_depth=3, init_max_depth=3, subtree_max_depth=4)},
     "--subtree-max-depth 4 exceeds --max-depth 3"),
    ({"strategy": "Paper"}, "--strategy 'Paper': choose one of paper, noise, islands"),
    ({"strategy": "islands", "lineages": 1}, "--strategy islands needs at least 2 lineages, got --lineages 1"),
    ({"strategy": "islands", "lineages": 2, "population": 5, "migrants": 5},
     "--migrants 5 would replace elite: at most 4 in a population of 5 with --elite 1"),
    ({"max_simulations": 19}, "--max-simulations 19 does not cover generation 0 (20 simulations)"),
    ({"generations": 0, "lineages": 0}, "--generations must be at least 1, got 0; --lineages must be at least 1, got 0"),
])
def test_bad_configurations_are_exact_one_line_errors(out, change, message):
    with pytest.raises(UsageError) as info:
        Evolution(cfg_of(**change), out, Evaluator("WORLD", Calls()))
    assert str(info.value) == message
    assert not (out / "checkpoint.json").exists()


def test_configuration_dicts_and_defaults():
    assert EvolveConfig().sims == 10 and EvolveConfig(world={"runs": 4}).sims == 4
    assert (EvolveConfig().generations, EvolveConfig().population, EvolveConfig().lineages,
            EvolveConfig().final_runs, EvolveConfig().hof_size, EvolveConfig().strategy,
            EvolveConfig().migration_interval, EvolveConfig().migrants, EvolveConfig().savings,
            EvolveConfig().max_simulations) == (200, 25, 1, 200, 10, "paper", 5, 1, True, 0)
    with pytest.raises(ValueError) as info:
        EvolveConfig.from_dict({**TINY.to_dict(), "zeta": 1, "alpha": 2})
    assert str(info.value) == "unknown configuration keys ['alpha', 'zeta']"
    d = TINY.to_dict()
    del d["variation"]
    assert EvolveConfig.from_dict(d).variation == Variation()


def test_resuming_a_checkpoint_whose_configuration_is_invalid(out):
    record(cfg_of(generations=1, final_runs=0), out)
    path = out / "checkpoint.json"
    ckpt = json.loads(path.read_text())
    ckpt["config"]["variation"]["elite"] = 5  # each field is in range (the schema checks that): not together
    path.write_text(json.dumps(ckpt))
    with pytest.raises(UsageError) as info:
        Evolution.resume(out, Evaluator("WORLD", Calls()))
    assert str(info.value) == f"{path}: config: --elite 5 leaves no offspring in a population of 5"


# ---------------------------------------------------------------------------- broken simulators


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "0.5", None])
def test_a_non_finite_fitness_is_refused_and_nothing_of_its_generation_saved(out, bad):
    target = {}

    def broken(text, world_json, seed, start, stop):
        runs = fitness(text, world_json, seed, start, stop)
        if seed == seed_for(TINY.seed, EVAL, 1, 1) and not target:
            target["text"] = text
            runs[1] = bad
        return runs

    with pytest.raises(KbtError) as info:
        record(TINY, out, fn=broken)
    assert str(info.value) == (f"kbt evolve: the simulator returned fitness {bad!r} for run 1 of seed "
                               f"{seed_for(TINY.seed, EVAL, 1, 1)} of tree {target['text'][:80]}; nothing of this "
                               "generation was saved")
    assert len(target["text"]) > 80 or "(" in target["text"]
    assert json.loads((out / "checkpoint.json").read_text())["generation"] == 0


def test_a_non_finite_final_fitness_names_its_run(out):
    def broken(text, world_json, seed, start, stop):
        runs = fitness(text, world_json, seed, start, stop)
        if seed == seed_for(TINY.seed, FINAL) and start == 2:
            runs[0] = float("-inf")
        return runs

    with pytest.raises(KbtError) as info:
        record(TINY, out, fn=broken)
    assert f"returned fitness -inf for run 2 of seed {seed_for(TINY.seed, FINAL)} of tree " in str(info.value)
    ckpt = json.loads((out / "checkpoint.json").read_text())
    assert ckpt["generation"] == 2 and ckpt["final"] is None and not (out / "final.json").exists()


def test_final_runs_in_batches_of_the_worlds_batch_default_ten(out):
    calls = Calls()
    cfg = cfg_of(generations=1, final_runs=23, world={"runs": 2}, lineages=1)
    ev = Evolution(cfg, out, Evaluator("WORLD", calls))
    ev.run()
    final = [c for c in calls.calls if c[1] == seed_for(TINY.seed, FINAL)]
    assert [(a, b) for _, _, a, b in final] == [(0, 10), (10, 20), (20, 23)]
    assert ev.final["fitness"] == fitness(final[0][0], "", seed_for(TINY.seed, FINAL), 0, 23)


def test_without_a_final_reevaluation(out):
    ev, summary, _rec, calls = record(cfg_of(final_runs=0, generations=2), out)
    assert "final" not in summary and "final_lineages" not in summary
    assert not (out / "final.json").exists() and json.loads((out / "checkpoint.json").read_text())["final"] is None
    text = (out / "best.bt").read_text()
    assert text.startswith("# kbt evolve: fittest individual, lineage") and "re-evaluated" not in text
    assert f"# seed {TINY.seed}, strategy paper, 2 of 2 generations, 2 lineage(s)\n" in text
    assert ev.done and all(c[1] != seed_for(TINY.seed, FINAL) for c in calls.calls)


def test_final_results_are_reused_only_for_the_same_runs_and_seed(out):
    ev, *_ = record(cfg_of(generations=1, lineages=1), out)
    calls = Calls()
    ev.evaluator = Evaluator("WORLD", calls)
    full = ev.final
    # a run from before per-lineage finals: the overall best's fields only
    ev.final = {k: v for k, v in full.items() if k != "lineages"}
    ev.reevaluate(3)
    assert calls.calls == [] and ev.final == full
    ev.reevaluate(4)  # other runs: computed again
    seed = seed_for(TINY.seed, FINAL)
    assert calls.calls == [(full["tree"], seed, 0, 2), (full["tree"], seed, 2, 4)] and ev.final["runs"] == 4
    assert ev.final["fitness"] == fitness(full["tree"], "", seed, 0, 4)
    calls.calls.clear()
    ev.reevaluate(4)  # the same again: kept
    assert calls.calls == []
    ev.final = {**ev.final, "seed": 1, "lineages": [{**e, "seed": 1} for e in ev.final["lineages"]]}
    ev.reevaluate(4)  # another seed's results are not reused
    assert len(calls.calls) == 2 and ev.final["seed"] == seed


def test_sem_and_an_empty_final_entry():
    assert run_module.sem([]) == 0.0 and run_module.sem([3.0]) == 0.0
    assert run_module.sem([1.0, 2.0, 4.0]) == statistics.stdev([1.0, 2.0, 4.0]) / math.sqrt(3)
    best = run_module.Best("mf()", 0.5, 1, 2)
    assert run_module._final_entry(best, 7, 0, []) == {
        "lineage": 1, "tree": "mf()", "generation": 2, "evolution_fitness": 0.5, "seed": 7, "runs": 0,
        "mean": 0.0, "std": 0.0, "sem": 0.0, "fitness": []}
    e = run_module._final_entry(best, 7, 2, [1.0, 2.0])
    assert (e["mean"], e["std"], e["sem"]) == (1.5, 0.5, statistics.stdev([1.0, 2.0]) / math.sqrt(2))


@pytest.mark.parametrize("where", ["new_individual", "breed"])
def test_a_tree_budget_error_while_breeding_is_a_usage_error(out, monkeypatch, where):
    from kbt.evolve.pset import TreeBudgetError

    real = getattr(run_module, where)

    def failing(*args):
        if where == "new_individual" or failing.n > 2:
            raise TreeBudgetError("no tree of depth 2..5 fits the budget")
        failing.n += 1
        return real(*args)

    failing.n = 0
    monkeypatch.setattr(run_module, where, failing)
    with pytest.raises(UsageError) as info:
        Evolution(TINY, out, Evaluator("WORLD", Calls())).run()
    assert str(info.value) == "no tree of depth 2..5 fits the budget"


@pytest.mark.parametrize("lineage, index, tree, message", [
    (0, 0, "seqm2(mf())", "invalid tree: seqm2 takes 2 children, got 1 (column 1 of its text)"),
    (1, 4, "seqm2(mf(), mf(), ", "invalid tree: "),
    (1, 2, "seqm8(mf(), mf(), mf(), mf(), mf(), mf(), mf(), mf())",
     "tree outside the evolved primitive set: "),
])
def test_an_invalid_tree_in_a_checkpoint_names_its_lineage_and_position(out, lineage, index, tree, message):
    record(cfg_of(generations=1, final_runs=0), out)
    path = out / "checkpoint.json"
    ckpt = json.loads(path.read_text())
    ckpt["lineages"][lineage]["population"][index]["tree"] = tree
    path.write_text(json.dumps(ckpt))
    with pytest.raises(UsageError) as info:
        Evolution.resume(out, Evaluator("WORLD", Calls()))
    assert str(info.value).startswith(f"{path}: lineage {lineage}, individual {index}: {message}")
    assert "\n" not in str(info.value)


def test_header_lines_are_escaped(out):
    table = {"plain text": "plain text", "a\nb": "a\\nb", "a\tb": "a\\tb", "a\rb": "a\\rb", "\x0c": "\\x0c",
             "\x7f": "\\x7f", "\u2028": "\\u2028", "é ü": "é ü", "\x00": "\\x00", "\U0001f600": "\U0001f600",
             "\u00a0": "\\xa0"}
    for text, want in table.items():
        assert header_safe(text) == want, text
    record(cfg_of(generations=1, final_runs=0, command="kbt evolve\n--seed 1"), out)
    assert "# command: kbt evolve\\n--seed 1\n" in (out / "best.bt").read_text()


def test_the_evaluator_the_worker_option_chooses():
    """(kbt/evolve/evaluate.py; test_evolve_evaluators.py drives the evaluators themselves.)"""
    from kbt.evolve.evaluate import PoolEvaluator, make_evaluator

    for workers in (0, 1):
        ev = make_evaluator("WORLD", workers, fn=fitness)
        assert type(ev) is Evaluator and ev.fn is fitness and ev.world_json == "WORLD"
    ev = make_evaluator("WORLD", 2, fn=fitness)
    try:
        assert type(ev) is PoolEvaluator and ev.fn is fitness and ev.pool._max_workers == 2
    finally:
        ev.close()


def test_elapsed_counts_the_time_of_the_final_re_evaluation(out):
    # the final re-evaluation's tasks (runs up to final_runs = 3) each take 30 ms; evolution's (2 runs) none
    def slow_final(text, world_json, seed, start, stop):
        if stop > TINY.world["runs"]:
            time.sleep(0.03)
        return fitness(text, world_json, seed, start, stop)

    t0 = time.perf_counter()
    ev, _, _, calls = record(TINY, out, slow_final)
    wall = time.perf_counter() - t0
    finals = sum(1 for c in calls.calls if c[3] > TINY.world["runs"])
    assert finals >= 1
    evolution = max(r["elapsed"] for lin in ev.lineages for r in lin.history)
    assert evolution + 0.03 * finals - 0.0005 <= ev.elapsed <= wall

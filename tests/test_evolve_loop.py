"""The generational loop's mechanics: seeds, elite, caching, checkpoints, resume.

These tests use a cheap deterministic fitness of the tree text and seed so
that hundreds of generations take a second; the simulator is exercised end
to end in test_evolve_cli.py.
"""

from __future__ import annotations

import json
import random
import re
import zlib
from pathlib import Path

import pytest

from kbt.errors import TreeError, UsageError
from kbt.evolve.evaluate import Evaluator, Interrupted
from kbt.evolve.operators import Variation
from kbt.evolve.run import (
    CHECKPOINT,
    EVAL,
    HISTORY,
    TIMING_COLUMNS,
    Evolution,
    EvolveConfig,
    Progress,
    seed_for,
)
from kbt.parse import parse_tree


class Counting:
    """A cheap fitness: favours trees with many mf(), plus seed-dependent noise.  Counts calls."""

    def __init__(self):
        self.calls: list[tuple[str, int, int, int]] = []

    def __call__(self, text: str, world_json: str, seed: int, start: int, stop: int) -> list[float]:
        self.calls.append((text, seed, start, stop))
        base = text.count("mf()") / (1 + len(text) / 40)
        return [base + zlib.crc32(f"{text}|{seed}|{i}".encode()) % 1000 / 1e4 for i in range(start, stop)]


CFG = EvolveConfig(generations=12, population=12, lineages=2, final_runs=7, seed=5,
                   world={"runs": 3, "batch": 3}, command="test", savings=False)


def _run(tmp_path, name="run", cfg=CFG, fn=None, stop=None):
    fn = fn or Counting()
    ev = Evolution(cfg, tmp_path / name, Evaluator("{}", fn), should_stop=stop)
    return ev, ev.run(), fn


def _no_timing(history_csv: str) -> list[list[str]]:
    rows = [line.split(",") for line in history_csv.splitlines()]
    keep = [i for i, c in enumerate(rows[0]) if c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in rows]


def _state(ckpt: dict) -> dict:
    return {k: v for k, v in ckpt.items() if k not in ("elapsed", "lineages")} | {
        "lineages": [{**lin, "history": [{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
                                         for r in lin["history"]]} for lin in ckpt["lineages"]]}


def test_same_seed_same_run_and_other_seed_other_run(tmp_path):
    a, _, _ = _run(tmp_path, "a")
    b, _, _ = _run(tmp_path, "b")
    assert _state(a.checkpoint()) == _state(b.checkpoint())
    assert (tmp_path / "a" / "best.bt").read_text() == (tmp_path / "b" / "best.bt").read_text()
    c, _, _ = _run(tmp_path, "c", EvolveConfig(**{**CFG.__dict__, "seed": 6}))
    assert _state(c.checkpoint())["lineages"] != _state(a.checkpoint())["lineages"]


def test_elite_are_not_reevaluated_and_duplicates_run_once(tmp_path):
    ev, _, fn = _run(tmp_path)
    per_gen: dict[tuple[int, int], list[str]] = {}
    bests = [ev.lineage_best(lin).tree for lin in ev.lineages]
    n_final = 3 * len(set(bests))  # each lineage's best (once a tree), in batches of 3 runs: 0-2, 3-5, 6
    for text, seed, start, stop in fn.calls[:-n_final]:
        assert (start, stop) == (0, 3)  # world runs = simulations per evaluation
        per_gen.setdefault(seed, []).append(text)
    # Exactly one seed per (lineage, generation), and no tree text twice in one.
    assert len(per_gen) == CFG.lineages * CFG.generations
    for li in range(CFG.lineages):
        for g in range(CFG.generations):
            texts = per_gen[seed_for(CFG.seed, EVAL, li, g)]
            assert len(texts) == len(set(texts))
            assert len(texts) <= (CFG.population if g == 0 else CFG.population - CFG.variation.elite)
    for lin in ev.checkpoint()["lineages"]:
        for row in lin["history"][1:]:
            assert row["evaluations"] + row["cached"] == CFG.population - CFG.variation.elite
    # The final re-evaluation of every lineage's best: one task a batch of runs.
    final = fn.calls[-n_final:]
    assert [(s, e) for _, _, s, e in final] == [(0, 3), (3, 6), (6, 7)] * len(set(bests))
    assert [t for t, _, _, _ in final[::3]] == list(dict.fromkeys(bests))
    assert ev.best().tree in bests
    entries = ev.final["lineages"]
    assert [e["lineage"] for e in entries] == [0, 1] and [e["tree"] for e in entries] == bests
    assert ev.final["tree"] == ev.best().tree


def test_best_fitness_never_drops_and_outputs_agree(tmp_path):
    _, summary, _ = _run(tmp_path)
    ckpt = json.loads((tmp_path / "run" / CHECKPOINT).read_text())
    for lin in ckpt["lineages"]:
        maxes = [r["max"] for r in lin["history"]]
        assert maxes == sorted(maxes)  # elitism, and elite keep their fitness
    best = max((p for lin in ckpt["lineages"] for p in lin["population"]), key=lambda p: p["fitness"])
    assert summary["best"]["fitness"] == best["fitness"] == ckpt["hall_of_fame"][0]["fitness"]
    text = (tmp_path / "run" / "best.bt").read_text()
    assert parse_tree(text) == parse_tree(best["tree"])
    assert "# command: test" in text and f"# seed {CFG.seed}" in text and "re-evaluated:" in text
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    assert len(final["fitness"]) == CFG.final_runs and final["tree"] == best["tree"]
    hist = (tmp_path / "run" / HISTORY).read_text().splitlines()
    assert len(hist) == 1 + CFG.generations * CFG.lineages
    simplified = (tmp_path / "run" / "best.simplified.bt").read_text()
    assert "simplified by kbt simplify" in simplified
    from kbt.simplify import simplify

    assert parse_tree(simplified) == simplify(parse_tree(best["tree"]))


@pytest.mark.parametrize("stop_after", [0, 1, 5, CFG.generations - 1, CFG.generations])
def test_interrupted_and_resumed_equals_uninterrupted(tmp_path, stop_after):
    ref, ref_summary, _ = _run(tmp_path, "ref")

    checks = {"n": 0}

    def stop() -> int:
        # Ask to stop in the middle of generation `stop_after` (after a few tasks).
        ev = holder["ev"]
        if ev.generation == stop_after - 1 and not ev.final_complete:
            checks["n"] += 1
            return 143 if checks["n"] > 3 else 0
        return 0

    holder: dict = {}
    fn = Counting()
    ev = Evolution(CFG, tmp_path / "cut", Evaluator("{}", fn), should_stop=stop)
    holder["ev"] = ev
    with pytest.raises(Interrupted) as info:
        ev.run()
    assert info.value.exit_code == 143 and "--resume" in str(info.value)
    where = ("before the first generation was complete" if stop_after == 0 else
             "during the final re-evaluation" if stop_after == CFG.generations else
             f"after generation {stop_after - 1}")
    assert f"kbt evolve: interrupted {where}; the checkpoint in {tmp_path / 'cut'} is intact; " \
           f"continue with: kbt evolve --resume {tmp_path / 'cut'}" == str(info.value)
    saved = json.loads((tmp_path / "cut" / CHECKPOINT).read_text()) if stop_after else None
    if saved is not None:
        assert saved["generation"] == stop_after - 1  # the last complete generation
    resumed = Evolution.resume(tmp_path / "cut", Evaluator("{}", Counting()))
    summary = resumed.run()
    assert _state(resumed.checkpoint()) == _state(ref.checkpoint())
    assert summary["best"] == ref_summary["best"] and summary["final"] == ref_summary["final"]
    for name in ("best.bt", "hall_of_fame.json", "final.json", "best.simplified.bt"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "ref" / name).read_text()
    history = [_no_timing((tmp_path / d / HISTORY).read_text()) for d in ("cut", "ref")]
    assert history[0] == history[1]


def test_checkpoint_is_plain_json_with_restorable_rng(tmp_path):
    _run(tmp_path, cfg=EvolveConfig(**{**CFG.__dict__, "final_runs": 0}))
    from kbt.simplify import simplify

    # Without a final re-evaluation the simplified best is still written beside best.bt.
    best = parse_tree((tmp_path / "run" / "best.bt").read_text())
    assert parse_tree((tmp_path / "run" / "best.simplified.bt").read_text()) == simplify(best)
    ckpt = json.loads((tmp_path / "run" / CHECKPOINT).read_text())
    assert ckpt["format"] == "kbt-evolve-checkpoint" and ckpt["generation"] == CFG.generations - 1
    lin = ckpt["lineages"][0]
    state = (lin["rng"][0], tuple(lin["rng"][1]), lin["rng"][2])
    random.setstate(state)
    assert random.getstate() == state
    for p in lin["population"]:
        parse_tree(p["tree"])
        assert isinstance(p["fitness"], float)
    assert EvolveConfig.from_dict(ckpt["config"]) == EvolveConfig(**{**CFG.__dict__, "final_runs": 0})
    assert ckpt["final"] is None and not (tmp_path / "run" / "final.json").exists()


def test_resume_of_a_finished_run_changes_nothing(tmp_path):
    _, summary, _ = _run(tmp_path)
    fn = Counting()
    again = Evolution.resume(tmp_path / "run", Evaluator("{}", fn))
    assert again.run() == summary and fn.calls == []


@pytest.mark.parametrize("content, message", [
    (None, "no checkpoint.json here"),
    ("{not json", "not valid JSON"),
    ('{"format": "other"}', "not a kbt evolve checkpoint"),
    ('{"format": "kbt-evolve-checkpoint", "version": 99}', "checkpoint version 99"),
    ('{"format": "kbt-evolve-checkpoint", "version": 1, "config": {}}', "not a valid kbt evolve checkpoint"),
    (b'{"format": "kbt-evolve-checkpoint", "\xff\xfe\x00', "not UTF-8 text"),
    ('{"format": "kbt-evolve-checkpoint", "vers', "not valid JSON"),  # truncated
])
def test_bad_checkpoints_are_clear_errors(tmp_path, content, message):
    if isinstance(content, bytes):
        (tmp_path / CHECKPOINT).write_bytes(content)
    elif content is not None:
        (tmp_path / CHECKPOINT).write_text(content)
    with pytest.raises(UsageError, match=message):
        Evolution.resume(tmp_path, Evaluator("{}", Counting()))


@pytest.mark.parametrize("lineage, index, tree, message", [
    (0, 0, "seqm2(mf())", "seqm2 takes 2 children, got 1"),
    (1, 4, "seqm2(mf(), bogus())", "bogus"),
    (1, 11, "seqm2(mf(), ", "invalid tree"),
    (0, 3, "seqm8(mf(), mf(), mf(), mf(), mf(), mf(), mf(), mf())", "outside the evolved primitive set"),
])
def test_invalid_tree_in_checkpoint_names_lineage_and_individual(tmp_path, lineage, index, tree, message):
    _run(tmp_path, cfg=EvolveConfig(**{**CFG.__dict__, "generations": 2, "final_runs": 0}))
    path = tmp_path / "run" / CHECKPOINT
    ckpt = json.loads(path.read_text())
    ckpt["lineages"][lineage]["population"][index]["tree"] = tree
    path.write_text(json.dumps(ckpt))
    with pytest.raises(UsageError) as info:
        Evolution.resume(tmp_path / "run", Evaluator("{}", Counting()))
    text = str(info.value)
    assert f"checkpoint.json: lineage {lineage}, individual {index}: " in text and message in text
    assert "\n" not in text and not isinstance(info.value, TreeError)


@pytest.mark.parametrize("change, message", [
    ({"population": 3, "variation": Variation(elite=3)}, "leaves no offspring"),
    ({"generations": 0}, "--generations must be at least 1"),
    ({"variation": Variation(crossover=1.5)}, "--crossover is a probability"),
    ({"variation": Variation(init_min_depth=4, init_max_depth=3)}, "--init-max-depth 3 is below"),
    ({"variation": Variation(max_depth=4)}, "--init-max-depth 5 exceeds --max-depth 4"),
])
def test_bad_configurations_are_refused(tmp_path, change, message):
    with pytest.raises(UsageError, match=message):
        Evolution(EvolveConfig(**{**CFG.__dict__, **change}), tmp_path, Evaluator("{}", Counting()))


def test_progress_hears_every_generation(tmp_path):
    seen = []

    class P(Progress):
        def generation(self, generation, best, mean, evaluations):
            seen.append((generation, best >= mean, evaluations))

    Evolution(CFG, tmp_path / "p", Evaluator("{}", Counting()), progress=P()).run()
    assert [g for g, _, _ in seen] == list(range(CFG.generations)) and all(ok for _, ok, _ in seen)


def test_the_checkpoint_is_written_last_so_it_never_runs_ahead_of_the_other_files(tmp_path, monkeypatch):
    """After every single file write, what the checkpoint records (its generation,
    its final re-evaluation) is already in history.csv, best.bt and final.json:
    a run killed between two writes resumes from a checkpoint the other files
    do not lag behind.  The writes are real; the test only looks after each."""
    import kbt.evolve.run as run_module

    out = tmp_path / "run"
    seen: list[tuple[str, int, int, bool]] = []
    real = run_module.write_atomic

    def observed(path, data, *args, **kwargs):
        real(path, data, *args, **kwargs)
        if not (out / CHECKPOINT).exists():
            return
        ckpt = json.loads((out / CHECKPOINT).read_text())
        rows = (out / HISTORY).read_text().splitlines()[1:] if (out / HISTORY).exists() else []
        done = max((int(r.split(",")[1]) for r in rows), default=-1)
        best = (out / "best.bt").read_text() if (out / "best.bt").exists() else ""
        seen.append((Path(path).name, ckpt["generation"], done, ckpt["final"] is not None))
        assert ckpt["generation"] <= done, f"checkpoint at generation {ckpt['generation']}, history at {done}"
        if ckpt["generation"] >= 0:
            m = re.search(rf"(\d+) of {CFG.generations} generations", best)
            assert m and int(m[1]) >= ckpt["generation"] + 1, "best.bt behind the checkpoint"
        if ckpt["final"] is not None and "tree" in ckpt["final"]:  # complete (a partial one is resumable)
            assert json.loads((out / "final.json").read_text()) == ckpt["final"]

    monkeypatch.setattr(run_module, "write_atomic", observed)
    Evolution(CFG, out, Evaluator("{}", Counting())).run()
    names = [name for name, *_ in seen]
    assert names.count(CHECKPOINT) >= CFG.generations and seen[-1][0] == CHECKPOINT
    assert seen[-1][1:] == (CFG.generations - 1, CFG.generations - 1, True)


def test_an_evaluation_task_is_the_simulators_fitness_of_exactly_its_runs():
    """The worker-side function evolve sends its tasks to, against kbt.sim
    directly (in this process): runs start..stop-1, no other, each run's
    derated fitness; the individual's fitness is kbt.sim.evaluate's."""
    from kbt.evolve.evaluate import mean_fitness, simulate_task
    from kbt.sim import World, evaluate, simulate

    world = {"test_length": 60.0, "batch": 4}
    from kbt.format import format_tree
    from kbt.io import read_tree

    text = format_tree(read_tree("trees/paper_fig5.bt"), True).strip()
    w, tree = World.from_dict(world), parse_tree(text)
    got = simulate_task(text, json.dumps(world, sort_keys=True), 11, 2, 7)
    want = [r.fitness for r in simulate(tree, w, 11, range(2, 7))]
    assert got == want and len(set(want)) > 1, want
    assert mean_fitness(got) == evaluate(tree, w, 11, range(2, 7))

"""Exact savings (kbt/evolve/savings.py): same results, fewer simulations.

- the two facts the savings rest on, checked against the simulator itself:
  a tree that never moves scores 0 in every run, and a tree simulates
  exactly (robot trajectories included) like its simplified form;
- a real `kbt evolve` run with savings and the same run with --no-savings
  write the same files, byte for byte, apart from the counters of
  simulations (history.csv's SAVINGS_COLUMNS, the checkpoint's
  `evaluations`), the timings and the command line;
- loop mechanics on a cheap fitness that obeys the same two facts.
"""

from __future__ import annotations

import json
import random
import zlib

import numpy as np
import pytest
from test_evolve_cli import SMALL_WORLD, kbt

from kbt.evolve.convert import text_of
from kbt.evolve.evaluate import Evaluator
from kbt.evolve.operators import Variation, new_individual
from kbt.evolve.run import CHECKPOINT, HISTORY, SAVINGS_COLUMNS, TIMING_COLUMNS, Evolution, EvolveConfig
from kbt.evolve.savings import can_move, motionless_world, savings_key
from kbt.nodes import Move, walk
from kbt.parse import parse_tree
from kbt.simplify import simplify

SMALL = {"test_length": 20.0, "nest_radius": 0.06, "food_radius": 0.1, "grid_cols": 3, "grid_rows": 3,
         "grid_spacing": 0.04, "fitness_distance": 0.04, "runs": 3, "batch": 3}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "small.toml"
    path.write_text(SMALL_WORLD)
    return path


def _random_trees(n: int, seed: int) -> list[str]:
    random.seed(seed)
    return [text_of(new_individual(Variation())) for _ in range(n)]


@pytest.mark.parametrize("text, moves", [
    ("mf()", True),
    ("seqm2(failurel(), mf())", False),  # a sequence stops at a child that cannot succeed
    ("selm2(successl(), ml())", False),  # a selector stops at a child that cannot fail
    ("selm2(ifltcon(density, 0.5), ml())", True),
    ("probm2(1.0, set(scratchpad, 1.0), mr())", True),  # a single-precision draw can be 1.0
    ("probm2(0.5, set(scratchpad, 1.0), failured(set(scratchpad, 0.0)))", False),
    ("probm2(0.5, set(scratchpad, 1.0), mr())", True),
    ("repeat(3, successd(set(send_signal, 1.0)))", False),
    ("seqm2(ifltcon(scratchpad, -0.5), mf())", False),  # scratchpad is 0 or never below -0.5
])
def test_can_move_follows_the_simplifier_analysis(text, moves):
    tree = parse_tree(text)
    assert (savings_key(text) is not None) is moves
    # can_move is never wrong in the certain direction: False means no move survives simplify
    if not can_move(tree):
        assert not any(isinstance(n, Move) for n in walk(simplify(tree)))


def test_trees_that_never_move_score_zero_in_the_simulator():
    from kbt.sim import World, simulate

    small = World.from_dict({**World().to_dict(), **SMALL})
    assert motionless_world(small.to_dict()) and motionless_world(World().to_dict())
    still = [t for t in _random_trees(300, 1) if savings_key(t) is None][:6]
    assert len(still) == 6
    for text in still:
        results = simulate(parse_tree(text), small, 5, range(3), record=True)
        assert [r.fitness for r in results] == [0.0, 0.0, 0.0]
        for r in results:  # nobody moves at all
            pos = np.asarray(r.trajectory.x), np.asarray(r.trajectory.y)
            assert all(np.all(p == p[:1]) for p in pos)


@pytest.mark.parametrize("overrides, ok", [
    ({}, True),
    ({"grid_spacing": 0.032}, False),  # discs touch: contacts could push
    ({"grid_spacing": 0.02}, False),
    ({"grid_cols": 1, "grid_rows": 1, "grid_spacing": 0.001}, True),
    ({"arena_width": 0.2, "grid_cols": 5}, False),  # the grid reaches the walls
])
def test_motionless_world_condition(overrides, ok):
    from kbt.sim import World

    assert motionless_world({**World().to_dict(), **overrides}) is ok


def test_a_tree_simulates_exactly_like_its_simplified_form():
    from kbt.sim import World, simulate

    small = World.from_dict({**World().to_dict(), **SMALL})
    checked = 0
    for text in _random_trees(200, 2):
        tree = parse_tree(text)
        simple = simplify(tree)
        if simple == tree or savings_key(text) is None:
            continue
        a = simulate(tree, small, 9, range(2), record=True)
        b = simulate(simple, small, 9, range(2), record=True)
        for ra, rb in zip(a, b):
            assert (ra.food, ra.pickups) == (rb.food, rb.pickups)
            assert np.array_equal(np.asarray(ra.trajectory.x), np.asarray(rb.trajectory.x))
            assert np.array_equal(np.asarray(ra.trajectory.y), np.asarray(rb.trajectory.y))
        checked += 1
        if checked == 6:
            break
    assert checked == 6


class Consistent:
    """A cheap fitness obeying the savings' two facts: 0 for trees that never move, and a
    function of the savings key (simplified text, probm tags, derating) and the seed."""

    def __init__(self):
        self.calls = []

    def __call__(self, text, world_json, seed, start, stop):
        self.calls.append((text, seed, start, stop))
        key = savings_key(text)
        if key is None:
            return [0.0] * (stop - start)
        return [zlib.crc32(f"{key}|{seed}|{i}".encode()) % 1000 / 1e4 + key[0].count("mf()") / 10
                for i in range(start, stop)]


CFG = EvolveConfig(generations=15, population=14, lineages=2, final_runs=4, seed=2,
                   world={"runs": 3, "batch": 3}, command="test")


def _strip_checkpoint(ckpt: dict) -> dict:
    ckpt = json.loads(json.dumps(ckpt))
    del ckpt["config"]["savings"], ckpt["evaluations"], ckpt["elapsed"]
    for lin in ckpt["lineages"]:
        for row in lin["history"]:
            for c in SAVINGS_COLUMNS + TIMING_COLUMNS:
                del row[c]
    return ckpt


def _strip_history(text: str) -> list[list[str]]:
    rows = [line.split(",") for line in text.splitlines()]
    keep = [i for i, c in enumerate(rows[0]) if c not in SAVINGS_COLUMNS + TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in rows]


@pytest.mark.parametrize("strategy", ["paper", "noise", "islands"])
def test_savings_change_nothing_but_the_counters(tmp_path, strategy):
    runs = {}
    for savings in (True, False):
        cfg = EvolveConfig(**{**CFG.__dict__, "savings": savings, "strategy": strategy})
        fn = Consistent()
        ev = Evolution(cfg, tmp_path / str(savings), Evaluator("{}", fn))
        ev.run()
        runs[savings] = (ev, fn)
    on, off = tmp_path / "True", tmp_path / "False"
    for name in ("best.bt", "best.simplified.bt", "hall_of_fame.json", "final.json"):
        assert (on / name).read_bytes() == (off / name).read_bytes()
    assert _strip_history((on / HISTORY).read_text()) == _strip_history((off / HISTORY).read_text())
    assert _strip_checkpoint(json.loads((on / CHECKPOINT).read_text())) == \
        _strip_checkpoint(json.loads((off / CHECKPOINT).read_text()))
    ev_on, fn_on = runs[True]
    ev_off, _ = runs[False]
    rows = [r for lin in ev_on.lineages for r in lin.history]
    static = sum(r["static"] for r in rows)
    merged = sum(r["merged"] for r in rows)
    assert static > 0 and merged > 0
    saved = sum(r["saved"] for r in rows)
    assert saved == (static + merged) * 3
    assert ev_off.simulations - ev_on.simulations == saved
    assert all(savings_key(t) is not None for t, *_ in fn_on.calls)  # no motionless tree simulated
    assert sum(r["saved"] for lin in ev_off.lineages for r in lin.history) == 0


def test_savings_with_the_simulator_write_the_same_files(world, tmp_path):
    args = ["--world", str(world), "--generations", "5", "--population", "10", "--lineages", "2",
            "--final-runs", "6", "--seed", "11", "-q"]
    kbt("evolve", "-o", str(tmp_path / "on"), *args)
    kbt("evolve", "-o", str(tmp_path / "off"), "--no-savings", *args)
    on, off = tmp_path / "on", tmp_path / "off"

    def no_command(text: str) -> str:
        return "".join(line for line in text.splitlines(True) if not line.startswith("# command: "))

    for name in ("best.bt", "best.simplified.bt"):
        assert no_command((on / name).read_text()) == no_command((off / name).read_text())
    for name in ("hall_of_fame.json", "final.json"):
        assert (on / name).read_bytes() == (off / name).read_bytes()
    assert _strip_history((on / HISTORY).read_text()) == _strip_history((off / HISTORY).read_text())
    a, b = (_strip_checkpoint(json.loads((d / CHECKPOINT).read_text())) for d in (on, off))
    assert "--no-savings" in b["config"].pop("command") and "--no-savings" not in a["config"].pop("command")
    assert a == b
    ckpt = json.loads((on / CHECKPOINT).read_text())
    rows = [r for lin in ckpt["lineages"] for r in lin["history"]]
    assert sum(r["static"] for r in rows) > 0 and sum(r["saved"] for r in rows) > 0
    off_rows = [r for lin in json.loads((off / CHECKPOINT).read_text())["lineages"] for r in lin["history"]]
    assert sum(r["simulations"] for r in off_rows) - sum(r["simulations"] for r in rows) == \
        sum(r["saved"] for r in rows)


def test_savings_key_includes_the_derating_and_the_probm_tags():
    # Same simplified text, different probm tags: different draws, so no sharing.
    a = "seqm2(probm2(0.5, successl(), successl()), probm2(0.3, mf(), ml()))"
    b = "probm2(0.3, mf(), ml())"
    sa, sb = simplify(parse_tree(a)), simplify(parse_tree(b))
    from kbt.format import format_tree

    assert format_tree(sa, compact=True) == format_tree(sb, compact=True)
    assert savings_key(a) == ("probm2(0.3, mf(), ml())", (1,), 1.0)
    assert savings_key(b) == ("probm2(0.3, mf(), ml())", (0,), 1.0)
    # A tree large enough to be derated does not share with its small simplified form.
    dead = ", ".join(["set(scratchpad, 0.5)"] * 60)
    big = f"seqm2(mf(), successd(seqm2(successl(), selm3(failurel(), seqm60({dead}), seqm60({dead})))))"
    assert savings_key(big)[:2] == savings_key("mf()")[:2]
    assert savings_key(big)[2] < 1.0 == savings_key("mf()")[2]

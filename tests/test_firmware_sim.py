"""kbt sim --controller firmware: the firmware's host build in kbt's world against the model.

Every robot runs the program of `kbt firmware` (kbt_host.c's world loop, one
C call a physics step); the world (bodies, start, noise, biases, reception
draws) is kbt sim's, on kbt's engine and on pymunk's.  The slow tests hold the two controllers' mean fitness
over 200 runs within 3 combined standard errors, for trees/forward.bt and
trees/paper_fig5.bt (figures: benchmarks/firmware_vs_model.py, README).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from kbt.firmware import Config
from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.engine import simulate

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _compiler():
    if not (shutil.which("cc") or shutil.which("gcc")):
        if os.environ.get("CI"):
            pytest.fail("no C compiler under CI: apt-get install gcc")
        pytest.skip("no C compiler: apt-get install gcc")


def fitness(results) -> np.ndarray:
    return np.array([r.fitness for r in results])


def close(a: np.ndarray, b: np.ndarray, k: float = 3.0) -> tuple[bool, float]:
    sem = np.hypot(a.std(ddof=1) / np.sqrt(a.size), b.std(ddof=1) / np.sqrt(b.size))
    return abs(a.mean() - b.mean()) <= k * sem, float((b.mean() - a.mean()) / sem)


@pytest.mark.parametrize("physics", ["kbt", "pymunk"])
def test_deterministic_and_close_on_ten_runs(physics):
    from kbt.firmware.sim import simulate_firmware

    tree = read_tree(str(ROOT / "trees" / "paper_fig5.bt"))
    w = World(physics=physics)
    a = simulate_firmware(tree, w, 3, range(10))
    b = simulate_firmware(tree, w, 3, range(10))
    assert [(r.food, r.pickups) for r in a] == [(r.food, r.pickups) for r in b]
    assert sum(r.food for r in a) > 0
    ok, z = close(fitness(simulate(tree, w, 3, range(10))), fitness(a))
    assert ok, z


def test_the_classifier_matters():
    """Region sensing goes through the program's classifier: a threshold no light passes finds no food."""
    from kbt.firmware.sim import simulate_firmware

    tree = read_tree(str(ROOT / "trees" / "forward.bt"))
    w = World(test_length=60.0, batch=2)
    blind = Config.from_world(w, classifier="ambient", ambient_nest_below=0, ambient_food_above=1023)
    assert all(r.pickups == 0 for r in simulate_firmware(tree, w, 0, range(2), config=blind))
    seeing = Config.from_world(w, classifier="ambient")
    dlp = simulate_firmware(tree, w, 0, range(2))
    amb = simulate_firmware(tree, w, 0, range(2), config=seeing)
    assert [r.pickups for r in dlp] == [r.pickups for r in amb]  # both classifiers read the same regions


@pytest.mark.slow
@pytest.mark.parametrize("physics", ["kbt", "pymunk"])
@pytest.mark.parametrize("name", ["forward", "paper_fig5"])
def test_200_runs_match_the_model(name, physics):
    from kbt.firmware.sim import simulate_firmware

    tree = read_tree(str(ROOT / "trees" / f"{name}.bt"))
    w = World(physics=physics)
    model = fitness(simulate(tree, w, 0, range(200)))
    firmware = fitness(simulate_firmware(tree, w, 0, range(200), workers=2))
    ok, z = close(model, firmware)
    assert ok, f"{name}: model {model.mean():.4f}, firmware {firmware.mean():.4f}, {z:.2f} combined sem"


@pytest.mark.slow
@pytest.mark.parametrize("physics", ["kbt", "pymunk"])
def test_workers_do_not_change_results(physics):
    from kbt.firmware.sim import simulate_firmware

    tree = read_tree(str(ROOT / "trees" / "paper_fig5.bt"))
    w = World(test_length=30.0, physics=physics)
    one = simulate_firmware(tree, w, 5, range(20))
    two = simulate_firmware(tree, w, 5, range(20), workers=2)
    assert [(r.run, r.food, r.pickups) for r in one] == [(r.run, r.food, r.pickups) for r in two]

"""The paper's reference figures (REFERENCE section 8) over 200 simulations each (slow).

Paper: trees/forward.bt about 0.03 (the best tree of generation 1, which only
moves forward), trees/paper_fig5.bt 0.075 (mean over 200 simulations).  kbt
gives 0.0300 +- 0.0008 and 0.0814 +- 0.0012 with its default engine (physics =
"kbt"), 0.0308 +- 0.0008 and 0.0812 +- 0.0013 with the pymunk reference (seed 0,
runs 0..199, mean +- its standard error; benchmarks/engine_fidelity.py).

The motion model follows the paper's text (two-wheel kinematics, 8 mm/s,
0.55 rad/s, noise every step, Box2D contacts) and, where the text is silent,
the authors' own simulator (kilobox): a turning robot moves ahead at half
the forward speed and turns about a point 5 mm behind its centre; the motors
pull velocities toward their goals by force and torque (damping 5 /s);
robots are discs with a disc's moment of inertia, friction 0.8 between
robots and 0.4 against the walls.  Contact friction is what brings both
figures down to the paper's: robots that meet lock together and turn each
other instead of sliding past (0.0498 and 0.1429 without it).  The move
nodes are not a cause: kbt.interp's moves succeed on the tick they set the
motors, exactly as the authors' tree engine (bts.c) does.

Fig 5's figure stays 0.006 (8%) above the paper's, about five standard
errors; what remains is not explained by the stored code (see the README).
Three guards.  In the default suite: runs 0..GOLDEN_RUNS-1 of both trees
(seed 0, the paper's world) must deliver exactly the food and pickups stored
in tests/golden/paper_figures.json, run by run, with the default engine and
with the pymunk reference -- any change to the model moves
some run -- and their mean must sit within the paper's loose tolerance.  A
deliberate model change (a new engine, a corrected parameter) regenerates the
golden file with

    python tests/test_sim_paper.py --write-golden

and says so in its commit.  Marked slow: the full 200-run figures of the README
against the README's table and against the paper.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.parallel import simulate_many

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden" / "paper_figures.json"
TREES = ("trees/forward.bt", "trees/paper_fig5.bt")
GOLDEN_RUNS = 30
RUNS = 200


ENGINES = ("kbt", "pymunk")  # the default engine and the pymunk reference


def simulated(path: str, runs: int, physics: str = "kbt", workers: int = 1):
    return simulate_many(read_tree(str(ROOT / path)), World(physics=physics), 0, range(runs), workers=workers)


def fitness(path: str, physics: str = "kbt", runs: int = RUNS) -> tuple[float, float]:
    f = np.array([r.fitness for r in simulated(path, runs, physics, workers=2)])
    return float(f.mean()), float(f.std() / np.sqrt(len(f)))


def golden_now() -> dict:
    engines = {}
    for physics in ENGINES:
        trees = engines[physics] = {}
        for path in TREES:
            res = simulated(path, GOLDEN_RUNS, physics)
            trees[path] = {"food": [r.food for r in res], "pickups": [r.pickups for r in res],
                           "mean_fitness": float(np.mean([r.fitness for r in res]))}
    return {"seed": 0, "runs": GOLDEN_RUNS, "world": "kbt.sim.World(physics=ENGINE), other parameters default",
            "regenerate": "python tests/test_sim_paper.py --write-golden", "engines": engines}


@pytest.fixture(scope="module")
def short_figures() -> dict:
    return golden_now()


@pytest.mark.parametrize("physics", ENGINES)
def test_paper_figures_regression_guard(short_figures, physics):
    golden = json.loads(GOLDEN.read_text())
    assert golden["runs"] == GOLDEN_RUNS and golden["seed"] == 0
    for path in TREES:
        want, got = golden["engines"][physics][path], short_figures["engines"][physics][path]
        moved = [i for i, (a, b) in enumerate(zip(want["food"], got["food"])) if a != b]
        assert got == want, (
            f"{physics} engine, {path}: runs {moved} deliver other food than tests/golden/paper_figures.json "
            f"(mean fitness {got['mean_fitness']:.4f}, golden {want['mean_fitness']:.4f}); if the model "
            "change is deliberate: python tests/test_sim_paper.py --write-golden")


@pytest.mark.parametrize("physics", ENGINES)
def test_paper_figures_near_the_papers_on_the_short_runs(short_figures, physics):
    forward = short_figures["engines"][physics]["trees/forward.bt"]["mean_fitness"]
    fig5 = short_figures["engines"][physics]["trees/paper_fig5.bt"]["mean_fitness"]
    assert abs(forward - 0.03) < 0.01
    assert abs(fig5 - 0.075) < 0.02
    assert fig5 > 2 * forward


@pytest.fixture(scope="module")
def figures() -> dict[str, tuple[float, float]]:
    return {p: fitness(p) for p in TREES}


@pytest.mark.slow
def test_reproduced_figures_are_stable(figures):
    # The runs are deterministic, so any change in the model moves these; the
    # slack is for rounding differences between platforms and pymunk builds.
    mean, sem = figures["trees/forward.bt"]
    assert abs(mean - 0.0300) < 3 * sem + 0.001
    mean, sem = figures["trees/paper_fig5.bt"]
    assert abs(mean - 0.0814) < 3 * sem + 0.001
    # Either way the evolved tree forages far better than only moving forward.
    assert figures["trees/paper_fig5.bt"][0] > 2 * figures["trees/forward.bt"][0]


@pytest.mark.slow
def test_figures_match_the_paper(figures):
    assert abs(figures["trees/forward.bt"][0] - 0.03) < 0.01
    assert abs(figures["trees/paper_fig5.bt"][0] - 0.075) < 0.015


@pytest.mark.slow
def test_reference_engine_figures_are_stable():
    mean, sem = fitness("trees/forward.bt", "pymunk")
    assert abs(mean - 0.0308) < 3 * sem + 0.001
    mean, sem = fitness("trees/paper_fig5.bt", "pymunk")
    assert abs(mean - 0.0812) < 3 * sem + 0.001


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-golden"]:
        sys.exit("usage: python tests/test_sim_paper.py --write-golden")
    import kbt

    if Path(kbt.__file__).resolve().parent != ROOT / "kbt":
        sys.exit(f"this would record {kbt.__file__}'s figures: run with PYTHONPATH={ROOT}")
    data = golden_now()
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(data, indent=1) + "\n")
    for physics, trees in data["engines"].items():
        for path, d in trees.items():
            print(f"{physics}: {path}: mean fitness {d['mean_fitness']:.4f} over runs 0..{GOLDEN_RUNS - 1}")

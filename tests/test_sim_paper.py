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
The regression test pins what this simulator gives; the paper test checks
both figures against the paper with the tolerances set before they were met.
"""

from __future__ import annotations

import numpy as np
import pytest

from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.parallel import simulate_many

pytestmark = pytest.mark.slow
RUNS = 200


def fitness(path: str, physics: str = "kbt") -> tuple[float, float]:
    res = simulate_many(read_tree(path), World(physics=physics), 0, range(RUNS), workers=2)
    f = np.array([r.fitness for r in res])
    return float(f.mean()), float(f.std() / np.sqrt(len(f)))


@pytest.fixture(scope="module")
def figures() -> dict[str, tuple[float, float]]:
    return {p: fitness(p) for p in ("trees/forward.bt", "trees/paper_fig5.bt")}


def test_reproduced_figures_are_stable(figures):
    # The runs are deterministic, so any change in the model moves these; the
    # slack is for rounding differences between platforms and pymunk builds.
    mean, sem = figures["trees/forward.bt"]
    assert abs(mean - 0.0300) < 3 * sem + 0.001
    mean, sem = figures["trees/paper_fig5.bt"]
    assert abs(mean - 0.0814) < 3 * sem + 0.001
    # Either way the evolved tree forages far better than only moving forward.
    assert figures["trees/paper_fig5.bt"][0] > 2 * figures["trees/forward.bt"][0]


def test_figures_match_the_paper(figures):
    assert abs(figures["trees/forward.bt"][0] - 0.03) < 0.01
    assert abs(figures["trees/paper_fig5.bt"][0] - 0.075) < 0.015


def test_reference_engine_figures_are_stable():
    mean, sem = fitness("trees/forward.bt", "pymunk")
    assert abs(mean - 0.0308) < 3 * sem + 0.001
    mean, sem = fitness("trees/paper_fig5.bt", "pymunk")
    assert abs(mean - 0.0812) < 3 * sem + 0.001

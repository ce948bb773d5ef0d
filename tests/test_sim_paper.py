"""The paper's reference figures (REFERENCE section 8) over 200 simulations each (slow).

`kbt sim` gives about 0.050 for trees/forward.bt and 0.164 for
trees/paper_fig5.bt, against the paper's 0.03 and 0.075.  The difference is
the move nodes' semantics, not a world parameter: kbt.interp (REFERENCE
section 1, from the authors' code) makes a move succeed on the tick it sets
the motors, so a robot whose tree reaches a move every tick drives every
tick; the paper's text has a move "returning running for one cycle, then
success", and if the motors are off on that success tick a forward-moving
robot drives only every other tick.  Simulated with that reading (an
experiment outside the code base, 100 runs), paper_fig5.bt gives
0.069 +- 0.001 against the paper's 0.075, and forward.bt 0.018 (the paper's
"about 0.03" is the best tree of generation 1, which may drive more often).  The paper-value test is an expected failure until the semantics
question is settled; the regression test pins what this simulator gives.
"""

from __future__ import annotations

import numpy as np
import pytest

from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.parallel import simulate_many

pytestmark = pytest.mark.slow
RUNS = 200


def fitness(path: str) -> tuple[float, float]:
    res = simulate_many(read_tree(path), World(), 0, range(RUNS), workers=2)
    f = np.array([r.fitness for r in res])
    return float(f.mean()), float(f.std() / np.sqrt(len(f)))


@pytest.fixture(scope="module")
def figures() -> dict[str, tuple[float, float]]:
    return {p: fitness(p) for p in ("trees/forward.bt", "trees/paper_fig5.bt")}


def test_reproduced_figures_are_stable(figures):
    mean, sem = figures["trees/forward.bt"]
    assert abs(mean - 0.0498) < 4 * sem + 0.002
    mean, sem = figures["trees/paper_fig5.bt"]
    assert abs(mean - 0.1646) < 4 * sem + 0.002
    # Either way the evolved tree forages far better than only moving forward.
    assert figures["trees/paper_fig5.bt"][0] > 2 * figures["trees/forward.bt"][0]


@pytest.mark.xfail(reason="move semantics: kbt.interp moves succeed at once, the paper's run for a cycle "
                          "first (see the module docstring)", strict=True)
def test_figures_match_the_paper(figures):
    assert abs(figures["trees/forward.bt"][0] - 0.03) < 0.01
    assert abs(figures["trees/paper_fig5.bt"][0] - 0.075) < 0.015

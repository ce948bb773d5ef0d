"""kbt sim: the kilobot foraging world of Jones et al. (DARS 2016), fast and faithful.

`World` holds every parameter (paper values by default); `simulate` runs a
tree in it and `evaluate` gives its fitness.  Run i's result depends only on
(tree, world, seed, i), bit for bit, however runs are grouped or spread over
workers.
"""

from .engine import RunResult, Trajectory, evaluate, iter_batches, run_batch, simulate
from .world import World

__all__ = ["RunResult", "Trajectory", "World", "evaluate", "iter_batches", "run_batch", "simulate"]

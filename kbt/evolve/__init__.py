"""kbt evolve: the paper's strongly typed genetic programming (DEAP), parallel and resumable.

- `pset`: the primitive set derived from the node table, typed ephemerals,
  tree generators measured in kbt depth.
- `convert`: DEAP expression <-> kbt node <-> DSL text, without eval.
- `operators`: individuals and the paper's variation step (DEAP operators).
- `evaluate`: tasks and evaluators (this process, local processes, Dask).
- `run`: the generational loop, checkpoints and outputs.
"""

from .convert import NotInPrimitiveSet, from_node, from_text, text_of, to_node
from .evaluate import DaskEvaluator, Evaluator, Interrupted, PoolEvaluator, Task, make_evaluator
from .operators import Individual, Variation, breed
from .pset import primitive_set
from .run import Evolution, EvolveConfig, Progress

__all__ = [
    "DaskEvaluator",
    "Evaluator",
    "Evolution",
    "EvolveConfig",
    "Individual",
    "Interrupted",
    "NotInPrimitiveSet",
    "PoolEvaluator",
    "Progress",
    "Task",
    "Variation",
    "breed",
    "from_node",
    "from_text",
    "make_evaluator",
    "primitive_set",
    "text_of",
    "to_node",
]

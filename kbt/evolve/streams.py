"""Private random streams for DEAP's operators and kbt's tree generators.

DEAP's operators (crossover, mutations, tournaments) and kbt's generators
(kbt/evolve/pset.py) call the functions of the `random` module, that is the
one process-wide generator.  Other threads draw from it too: a Dask client's
IO thread does whenever it sends a message of more than ten parts
(dask.sizeof samples long lists with `random.sample`), which happens when a
generation's futures are released, just as the next generation is bred.  A
lineage bred from the process-wide generator could therefore lose draws to
that thread, and a run would depend on timing.

`drawing_from(rng)` makes those modules draw from `rng`, a `random.Random`
of the caller's, for the duration of a `with` block: while it is active the
process-wide generator is neither read nor advanced by them, whatever other
threads do with it.  (Only the thread that breeds calls these modules.)
"""

from __future__ import annotations

import contextlib
import random
from collections.abc import Iterator
from types import ModuleType

from deap import gp
from deap.tools import selection


def drawing_modules() -> tuple[ModuleType, ...]:
    """The modules whose module-level `random` breeding draws from."""
    from . import operators, pset

    return (gp, selection, pset, operators)


@contextlib.contextmanager
def drawing_from(rng: random.Random) -> Iterator[random.Random]:
    """DEAP's operators and kbt's generators draw from `rng` inside the block."""
    modules = drawing_modules()
    saved = [m.random for m in modules]
    for m in modules:
        m.random = rng
    try:
        yield rng
    finally:
        for m, r in zip(modules, saved):
            m.random = r

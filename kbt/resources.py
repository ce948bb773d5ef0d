"""The tree's resources on the kilobot (REFERENCE section 6, equation 4).

One function, used by `kbt size`, `kbt compile`, the simulator's fitness
derating and evolution's height limit, so they cannot disagree.

tr_size is the byte size of the memory image the C runtime ticks
(`kbt.encode.encode(tree)` has exactly that length).  tr_stack charges
`stack_per_level` bytes for each level of depth: the paper's 16.  kbt's own
runtime (`kbt/runtime/bt.c`) costs less per level, `RUNTIME_STACK_PER_LEVEL`
bytes, read from avr-gcc's `-fstack-usage` report (tests/test_runtime.py
checks the paper's figure is never below the compiler's), so the model keeps
the paper's figure: it is the one the paper's results were derated with.
"""

from __future__ import annotations

from dataclasses import asdict

from .fastclass import dataclass
from .nodes import Node, count_nodes, depth, tree_bytes

TREE_BUDGET = 1024  # bytes of RAM for the tree's memory image
STACK_BUDGET = 500  # bytes of stack for its recursive tick
STACK_PER_LEVEL = 16  # bytes of stack one level of recursion costs (paper)
DERATE_FROM = 0.75  # k = 1 below this r_usage, falling linearly to 0 at 1.0

# Measured: one level of kbt's runtime recursion (tick_node's frame, return
# address included) with avr-gcc 5.4.0 -mmcu=atmega328p -Os.
RUNTIME_STACK_PER_LEVEL = 8
RUNTIME_MEASURED_WITH = "avr-gcc 5.4.0 -mmcu=atmega328p -Os"


@dataclass(frozen=True)
class Budget:
    """The kilobot's budget for a tree: RAM for its image, stack, and stack per level of depth."""

    tree_bytes: int = TREE_BUDGET
    stack_bytes: int = STACK_BUDGET
    stack_per_level: int = STACK_PER_LEVEL

    def __post_init__(self) -> None:
        for name in ("tree_bytes", "stack_bytes", "stack_per_level"):
            if getattr(self, name) <= 0:
                raise ValueError(f"budget {name} must be positive, got {getattr(self, name)}")

    def max_depth(self) -> int:
        """The deepest tree whose stack fits the budget."""
        return self.stack_bytes // self.stack_per_level

    def as_dict(self) -> dict:
        return asdict(self)


DEFAULT_BUDGET = Budget()  # the paper's


@dataclass(frozen=True)
class Resources:
    """A tree's resources against a budget (REFERENCE section 6) and its fitness derating k."""

    nodes: int
    tr_size: int  # bytes
    depth: int  # levels; a lone leaf is 1
    tr_stack: int  # bytes
    r_usage: float
    k: float  # fitness derating

    def as_dict(self) -> dict:
        return asdict(self)


def derating(r_usage: float) -> float:
    """k: 1 while r_usage < 0.75, linearly down to 0 at r_usage = 1 (0 beyond)."""
    if r_usage < DERATE_FROM:
        return 1.0
    return max(0.0, (1.0 - r_usage) / (1.0 - DERATE_FROM))


def resources(tree: Node, budget: Budget = DEFAULT_BUDGET) -> Resources:
    size = tree_bytes(tree)
    levels = depth(tree)
    stack = levels * budget.stack_per_level
    usage = max(size / budget.tree_bytes, stack / budget.stack_bytes)
    return Resources(count_nodes(tree), size, levels, stack, usage, derating(usage))

"""The behaviour tree ticked for many robots at once: the simulator's hot path.

`VectorTree(tree, n_robots)` keeps one set of node memories per robot and
ticks any subset of the robots in one call.  It means exactly what
`kbt.interp.Interpreter` means, tick for tick and bit for bit (the
differential tests in tests/test_vtree.py hold it to that); only the
representation differs: the tree is flattened into int32/float32 arrays
(`encode`) and walked by one numba kernel (`kbt.sim._vtree_kernels`) that is
compiled once per process, not per tree, so evolution can build a
`VectorTree` per individual for the cost of the encoding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..nodes import (
    N_ENTRIES,
    Compare,
    Const,
    Decorator,
    Entry,
    Fixed,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
)
from . import _vtree_kernels as _k


@dataclass(frozen=True)
class TreeCode:
    """A tree flattened for the kernel (layout: kbt/sim/_vtree_kernels.py)."""

    ints: np.ndarray  # int32: STRIDE fields per node, probm child lists, then n_keys
    floats: np.ndarray  # float32: per-node constants, then probm cumulative sums
    init_memory: np.ndarray  # int32, one entry per memory slot
    n_keys: int


def probm_keys(tree: Node) -> list[int]:
    """Draw stream key of each probm, in pre-order (the rule of kbt.interp)."""
    keys = []
    stack = [tree]
    while stack:
        n = stack.pop()
        if isinstance(n, Prob):
            keys.append(n.tag if n.tag is not None else len(keys))
        stack.extend(reversed(n.children))
    return keys


def cumulative(probs: tuple[float, ...]) -> list[float]:
    """probm's single-precision running sums, as `kbt.interp.choose` forms them."""
    out, acc = [], np.float32(0.0)
    for p in probs:
        acc = np.float32(acc + np.float32(p))
        out.append(float(acc))
    return out


def _entry(i: int) -> int:
    if not 0 <= i < N_ENTRIES:
        raise ValueError(f"blackboard entry {i} out of range 0..{N_ENTRIES - 1}")
    return i


def encode(tree: Node) -> TreeCode:
    """Flatten `tree` into the kernel's arrays (node ids in pre-order)."""
    order: list[tuple[Node, int]] = []  # (node, parent id), pre-order
    kids: list[list[int]] = []
    stack: list[tuple[Node, int]] = [(tree, -1)]
    while stack:
        n, parent = stack.pop()
        me = len(order)
        order.append((n, parent))
        kids.append([])
        if parent >= 0:
            kids[parent].append(me)
        stack.extend((c, me) for c in reversed(n.children))
    n_nodes = len(order)
    keys = iter(probm_keys(tree))

    rec = np.zeros((n_nodes, _k.STRIDE), dtype=np.int32)
    rec[:, _k.SIB] = -1
    rec[:, _k.SLOT] = -1
    consts = np.zeros(n_nodes, dtype=np.float32)
    child_lists: list[int] = []  # appended after the records
    cums: list[float] = []  # appended after the per-node constants
    init: list[int] = []
    all_keys: list[int] = []
    for i, (n, parent) in enumerate(order):
        r = rec[i]
        r[_k.PARENT] = parent
        for a, b in zip(kids[i], kids[i][1:]):
            rec[a, _k.SIB] = b
        if isinstance(n, (Seq, Sel, Prob, Repeat)):
            r[_k.SLOT] = len(init)
        match n:
            case Seq() | Sel():
                r[_k.KIND] = _k.K_SEQ if isinstance(n, Seq) else _k.K_SEL
                r[_k.A] = i + 1
                init.append(i + 1)
            case Prob(probs=probs):
                key = next(keys)
                if key < 0:
                    raise ValueError(f"probm tag must not be negative, got {key}")
                all_keys.append(key)
                r[_k.KIND] = _k.K_PROB
                r[_k.A] = key
                r[_k.B] = n_nodes * _k.STRIDE + len(child_lists)
                r[_k.C] = n_nodes + len(cums)
                r[_k.D] = len(probs)
                child_lists.extend(kids[i])
                cums.extend(cumulative(probs))
                init.append(-1)
            case Repeat(count=count):
                r[_k.KIND] = _k.K_REPEAT
                r[_k.A] = count
                init.append(0)
            case Decorator(result=result):
                r[_k.KIND] = _k.K_DECO
                r[_k.A] = int(result)
            case Fixed(result=result):
                r[_k.KIND] = _k.K_FIXED
                r[_k.A] = int(result)
            case Move(motor=motor):
                r[_k.KIND] = _k.K_MOVE
                r[_k.A] = motor
            case Set(entry=w, value=k):
                r[_k.KIND] = _k.K_SET
                r[_k.A] = _entry(w)
                consts[i] = k
            case Compare(op=op, left=Const(value=x), right=Const(value=y)):
                # Nothing to read: the outcome is fixed (values are single precision).
                r[_k.KIND] = _k.K_FIXED
                r[_k.A] = 0 if (x < y if op == "lt" else x >= y) else 1
            case Compare(op=op, left=left, right=right):
                lt = op == "lt"
                if isinstance(left, Entry) and isinstance(right, Entry):
                    r[_k.KIND] = _k.K_LT_EE if lt else _k.K_GE_EE
                    r[_k.A], r[_k.B] = _entry(left.index), _entry(right.index)
                elif isinstance(left, Entry):
                    r[_k.KIND] = _k.K_LT_EC if lt else _k.K_GE_EC
                    r[_k.A] = _entry(left.index)
                    consts[i] = right.value
                else:
                    r[_k.KIND] = _k.K_LT_CE if lt else _k.K_GE_CE
                    r[_k.B] = _entry(right.index)
                    consts[i] = left.value
            case _:
                raise TypeError(f"not a behaviour-tree node: {n!r}")
    n_keys = max(all_keys) + 1 if all_keys else 0
    ints = np.concatenate([rec.ravel(), np.array(child_lists + [n_keys], dtype=np.int32)])
    floats = np.concatenate([consts, np.array(cums, dtype=np.float32)])
    return TreeCode(
        np.ascontiguousarray(ints, dtype=np.int32),
        np.ascontiguousarray(floats, dtype=np.float32),
        np.array(init or [0], dtype=np.int32),
        n_keys,
    )


class VectorTree:
    """One tree, ticked for `n_robots` robots, each with its own node memories.

    `tick(bb, draws, robots)` ticks the robots listed in `robots`, in that
    order, exactly as `kbt.interp.Interpreter.tick` would tick each one:

    - `bb`: float32 C-contiguous (n_robots, 10), the blackboards.  Only rows
      in `robots` change: `motors` is zeroed and then set by moves, and
      `set` writes its entry.
    - `draws`: float32 C-contiguous (n_robots, max(n_keys, 1)); `draws[i, k]`
      is robot i's draw for probm stream k this tick, read only where a
      probm makes a fresh choice.
    - `robots`: int64 or int32 indices.

    Returns the root statuses (int8 `kbt.nodes.Status` values) in `robots`
    order.
    """

    def __init__(self, tree: Node, n_robots: int):
        self.tree = tree
        self.n_robots = int(n_robots)
        code = encode(tree)
        self.n_keys: int = code.n_keys
        self._ints = code.ints
        self._floats = code.floats
        self._init = code.init_memory
        self._mem = np.empty((self.n_robots, len(self._init)), dtype=np.int32)
        self._kernel = _k.compiled_kernel()
        self.reset()

    def reset(self) -> None:
        """Every robot back to the initial memories (as a fresh interpreter)."""
        self._mem[:] = self._init

    def tick(self, bb: np.ndarray, draws: np.ndarray, robots: np.ndarray) -> np.ndarray:
        try:
            return self._kernel(self._ints, self._floats, self._mem, bb, draws, robots)
        except TypeError:
            pass
        # Not the compiled layouts: convert what may be converted; bb is
        # written in place, so it must already be right.
        if not (isinstance(bb, np.ndarray) and bb.dtype == np.float32 and bb.flags.c_contiguous
                and bb.ndim == 2):
            raise TypeError("bb must be a C-contiguous float32 array of shape (n_robots, 10)")
        draws = np.ascontiguousarray(draws, dtype=np.float32)
        if draws.ndim != 2:
            raise TypeError("draws must be a float32 array of shape (n_robots, max(n_keys, 1))")
        robots = np.ascontiguousarray(robots, dtype=np.int64).reshape(-1)
        return self._kernel(self._ints, self._floats, self._mem, bb, draws, robots)

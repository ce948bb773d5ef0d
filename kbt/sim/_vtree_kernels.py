"""The numba kernel behind `kbt.sim.vtree.VectorTree`.

Kept in its own module so that numba's on-disk cache (keyed by this file's
contents) survives edits to the Python wrapper.  The kernel is one generic
tree walker that takes the tree as flat arrays, so it is compiled once per
process (or loaded from the cache) and never per tree.

Tree encoding (built by `kbt.sim.vtree.encode`): node i, numbered in
pre-order like `kbt.interp.Interpreter`, is the int32 record
`ints[i*STRIDE : (i+1)*STRIDE]`:

    KIND    one of the K_* codes below
    PARENT  parent node id (-1 for the root)
    SIB     next sibling's node id (-1 for the last child)
    SLOT    column of this node's memory in `mem` (-1 if it has none)
    A, B, C, D  per kind:
        seqm/selm  A = first child (resume point after a reset)
        probm      A = draw stream key, B = offset of the children list in
                   `ints`, C = offset of the cumulative sums in `floats`,
                   D = number of probabilities (children - 1)
        repeat     A = count
        successd/failured, successl/failurel   A = the fixed status
        mf/ml/mr   A = motor code
        comparisons  A = left entry, B = right entry (the constant, if any,
                   is `floats[i]`)
        set        A = entry (the value is `floats[i]`)

Memory per robot and slot: seqm/selm hold the child node id to resume at;
probm the running child's node id or -1; repeat the successes still to go
(0 when not running) -- the interpreter's memories, with child positions
replaced by node ids so the walk needs no child-list lookups.
"""

from __future__ import annotations

import functools

import numpy as np

STRIDE = 8
KIND, PARENT, SIB, SLOT, A, B, C, D = range(STRIDE)

K_SEQ, K_SEL, K_PROB, K_REPEAT, K_DECO = 0, 1, 2, 3, 4  # internal nodes: kind <= K_DECO
K_FIXED, K_MOVE, K_SET = 5, 6, 7
K_LT_EE, K_LT_EC, K_LT_CE, K_GE_EE, K_GE_EC, K_GE_CE = 8, 9, 10, 11, 12, 13

SUCCESS, FAILURE, RUNNING = 0, 1, 2
N_BB = 10


def tick_kernel(ints, floats, mem, bb, draws, robots):
    """Tick the tree once for each robot in `robots`; return the root statuses.

    A robot's tick is a walk down to a leaf and back up, driven by the parent
    and sibling links, so no stack is needed whatever the depth.
    """
    n = robots.shape[0]
    out = np.empty(n, np.int8)
    n_rob = mem.shape[0]
    if bb.shape[0] < n_rob or bb.shape[1] < N_BB:
        raise ValueError("bb must have shape (n_robots, 10)")
    n_keys = ints[ints.shape[0] - 1]  # the encoder appends the key count
    if n_keys > 0 and (draws.shape[0] < n_rob or draws.shape[1] < n_keys):
        raise ValueError("draws must have shape (n_robots, n_keys)")
    for q in range(n):
        r = robots[q]
        if r < 0 or r >= n_rob:
            raise IndexError("robot index out of range")
        bb[r, 0] = 0.0
        node = 0
        while True:
            # Down: enter `node`, following remembered or first children,
            # until a leaf gives a status.
            while True:
                base = node * STRIDE
                kind = ints[base + KIND]
                if kind == K_SEQ or kind == K_SEL:
                    node = mem[r, ints[base + SLOT]]
                elif kind == K_PROB:
                    c = mem[r, ints[base + SLOT]]
                    if c < 0:
                        # kbt.interp.choose: the first cumulative sum above x.
                        x = draws[r, ints[base + A]]
                        off = ints[base + C]
                        m = ints[base + D]
                        j = 0
                        while j < m and not floats[off + j] > x:
                            j += 1
                        c = ints[ints[base + B] + j]
                    node = c
                elif kind == K_REPEAT:
                    slot = ints[base + SLOT]
                    if mem[r, slot] == 0:
                        mem[r, slot] = ints[base + A]
                    node = node + 1
                elif kind == K_DECO:
                    node = node + 1
                else:
                    if kind == K_MOVE:
                        if bb[r, 0] != 0.0:
                            s = RUNNING
                        else:
                            bb[r, 0] = ints[base + A]
                            s = SUCCESS
                    elif kind == K_FIXED:
                        s = ints[base + A]
                    elif kind == K_SET:
                        bb[r, ints[base + A]] = floats[node]
                        s = SUCCESS
                    else:
                        if kind == K_LT_EE or kind == K_GE_EE:
                            x = bb[r, ints[base + A]]
                            y = bb[r, ints[base + B]]
                        elif kind == K_LT_EC or kind == K_GE_EC:
                            x = bb[r, ints[base + A]]
                            y = floats[node]
                        else:
                            x = floats[node]
                            y = bb[r, ints[base + B]]
                        if kind <= K_LT_CE:
                            s = SUCCESS if x < y else FAILURE
                        else:
                            s = SUCCESS if x >= y else FAILURE
                    break
            # Up: hand status `s` of `node` to its parent, until a parent
            # moves on to another child (descend again) or the root is done.
            descend = False
            while node != 0:
                c = node
                node = ints[c * STRIDE + PARENT]
                base = node * STRIDE
                kind = ints[base + KIND]
                if kind == K_SEQ or kind == K_SEL:
                    slot = ints[base + SLOT]
                    stop = FAILURE if kind == K_SEQ else SUCCESS
                    if s == RUNNING:
                        mem[r, slot] = c
                    elif s == stop:
                        mem[r, slot] = ints[base + A]
                    else:
                        nxt = ints[c * STRIDE + SIB]
                        if nxt >= 0:
                            node = nxt
                            descend = True
                            break
                        mem[r, slot] = ints[base + A]
                elif kind == K_PROB:
                    mem[r, ints[base + SLOT]] = c if s == RUNNING else -1
                elif kind == K_REPEAT:
                    slot = ints[base + SLOT]
                    if s == FAILURE:
                        mem[r, slot] = 0
                    elif s == SUCCESS:
                        left = mem[r, slot] - 1
                        mem[r, slot] = left
                        if left != 0:
                            s = RUNNING
                elif s != RUNNING:  # K_DECO
                    s = ints[base + A]
            if not descend:
                break
        out[q] = s
    return out


# Compiled eagerly for exactly these layouts, so a wrong dtype or a
# non-contiguous array is a TypeError at the call instead of a silent new
# compilation; robots may be int64 (numpy's default) or int32.
SIGNATURES = [
    f"int8[::1](int32[::1], float32[::1], int32[:, ::1], float32[:, ::1], float32[:, ::1], {t}[::1])"
    for t in ("int64", "int32")
]


@functools.cache
def compiled_kernel():
    """The jitted kernel, loaded from numba's cache or compiled (once per process)."""
    import numba

    try:
        return numba.njit(SIGNATURES, cache=True, nogil=True)(tick_kernel)
    except (RuntimeError, OSError):
        # No writable cache directory (read-only install, read-only home):
        # numba refuses cache=True with RuntimeError; compile in memory.
        return numba.njit(SIGNATURES, cache=False, nogil=True)(tick_kernel)

"""kbt's C random stream (kbt/sim/csim/krng.c) against numpy, draw for draw, and the runs it feeds.

The core draws each run's randomness itself, as numpy's
Generator(PCG64(SeedSequence([seed, run]))) would; `native.run_fed` passes
numpy's own draws in instead.  Oracles: numpy (the stream), run_fed (the
runs), and a subprocess's sys.modules (no numpy on the plain simulation path).
"""

from __future__ import annotations

import dataclasses
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kbt.io import read_tree
from kbt.sim import World, native
from kbt.sim.presets import PRESETS

FIG5 = read_tree("trees/paper_fig5.bt")


def fill(seed: int, run: int, ops):
    """native.rng_fill of ops whose uniforms are (3, count, 0, low, high), as numpy takes them."""
    return native.rng_fill(seed, run, [op if op[0] != 3 else (*op[:4], op[4] - op[3]) for op in ops])


def numpy_draws(seed: int, run: int, ops) -> list[int]:
    """What numpy draws for `fill`'s ops, as 64-bit patterns."""
    g = np.random.default_rng(np.random.SeedSequence([seed, run]))
    out: list[int] = []
    for op in ops:
        kind, count, arg = op[:3]
        if kind == 0:
            a = g.bit_generator.random_raw(count)
        elif kind == 1:
            a = g.integers(0, 2**32, count, dtype=np.uint32)
        elif kind == 2:
            a = g.random(count).view(np.uint64)
        elif kind == 3:
            a = g.uniform(op[3], op[4], count).view(np.uint64)
        elif kind == 4:
            a = g.integers(0, arg + 1, count, dtype=np.uint64 if arg + 1 >= 2**63 else np.int64)
        elif kind == 5:
            a = g.standard_normal(count).view(np.uint64)
        elif kind == 6:
            a = g.standard_normal(count, dtype=np.float32).view(np.uint32)
        else:
            a = g.random(count, dtype=np.float32).view(np.uint32)
        out += [int(v) for v in a]
    return out


SEEDS = st.one_of(st.integers(0, 2**32 + 2), st.integers(2**32 - 3, 2**32 + 3), st.integers(0, 2**130))
OP = st.one_of(
    st.tuples(st.integers(0, 2), st.integers(0, 9), st.just(0)),
    st.tuples(st.sampled_from([5, 6, 7]), st.integers(0, 40), st.just(0)),
    st.tuples(st.just(4), st.integers(0, 9), st.one_of(st.integers(0, 40), st.sampled_from(
        [0, 1, 2**31, 2**32 - 2, 2**32 - 1, 2**32, 2**40 + 7, 2**63, 2**64 - 2, 2**64 - 1]))),
    st.builds(lambda c, lo, d: (3, c, 0, lo, lo + d), st.integers(0, 5), st.floats(-1e3, 1e3),
              st.floats(0.0, 1e3)),
)


@settings(max_examples=150, deadline=None)
@given(seed=SEEDS, run=st.one_of(st.integers(0, 300), st.integers(0, 2**70)), ops=st.lists(OP, max_size=12))
def test_the_core_stream_is_numpys_draw_for_draw(seed, run, ops):
    # next32 buffers the upper half across any op (next64 and doubles leave the buffer alone)
    got, _ = fill(seed, run, ops)
    assert got == numpy_draws(seed, run, ops)


def test_float_normals_cover_the_tail_and_the_wedges():
    # 2 million float32 normals: about 0.25 % land in the tail strip (~270 % of which retry) or a wedge
    ops = [(6, 2_000_000, 0)]
    got, branches = fill(12345, 6, ops)
    ref = np.random.default_rng(np.random.SeedSequence([12345, 6])).standard_normal(2_000_000, dtype=np.float32)
    assert got == [int(v) for v in ref.view(np.uint32)]
    assert branches[2] > 100 and branches[3] > 10_000, branches  # float tail, float wedge
    assert np.abs(ref).max() > 3.6541528853610088  # values beyond r: the tail's results were compared


def test_double_normals_cover_the_tail_and_the_wedges():
    got, branches = fill(2**32 - 1, 2**40, [(5, 400_000, 0)])
    ref = np.random.default_rng(np.random.SeedSequence([2**32 - 1, 2**40])).standard_normal(400_000)
    assert got == [int(v) for v in ref.view(np.uint64)]
    assert branches[0] > 10 and branches[1] > 1000, branches


def run_draws(seed, run, w: World):
    """native.run's draws in order, as ops (the noise for n_steps x n x 2, the clocks last)."""
    n = w.n_robots
    ops = [(3, n, 0, -np.pi, np.pi), (4, n, w.tick_steps - 1), (5, 2 * n, 0), (0, 1, 0),
           (6, w.n_steps * n * 2, 0)]
    if w.kilotick > 0:
        ops += [(5, n, 0), (3, n, 0, 0.0, w.clock_offset)]
    return ops


@pytest.mark.parametrize("n,seed,run", [(1, 0, 0), (4, 7, 1), (25, 2**32, 3), (36, 2**64 + 1, 2**33)])
def test_a_runs_whole_stream_including_the_kilobox_clocks(n, seed, run):
    side = int(n**0.5)
    kw = {**PRESETS["kilobox"].overrides, "start_poses": ()}
    w = World(physics="kbt", grid_cols=side, grid_rows=side, test_length=20.0, **kw)
    assert w.kilotick > 0
    ops = run_draws(seed, run, w)
    got, _ = fill(seed, run, ops)
    assert got == numpy_draws(seed, run, ops)


def test_the_ziggurat_header_is_what_its_script_writes():
    r = subprocess.run([sys.executable, "scripts/ziggurat_tables.py", "--check"], check=False)
    assert r.returncode == 0, "kbt/sim/csim/kzig.h differs from scripts/ziggurat_tables.py's output"


def test_seed_words_are_seedsequences():
    from numpy.random.bit_generator import _coerce_to_uint32_array

    for seed, run in [(0, 0), (2**32 - 1, 2**32), (2**100 + 3, 0), (5, 2**64)]:
        assert native.seed_words(seed, run) == [int(v) for v in _coerce_to_uint32_array([seed, run])]


def result_key(res):
    t = res.trajectory
    arrays = () if t is None else tuple(np.ascontiguousarray(getattr(t, f)).tobytes() for f in
                                        ("time", "x", "y", "heading", "motor", "carrying", "blackboard", "draws"))
    return res.run, res.food, res.pickups, struct.pack("<d", res.fitness), native.last_contacts, arrays


TREES = ["trees/paper_fig5.bt", "trees/forward.bt", "trees/evolved/paper25_lineage03.bt"]
WORLDS = {
    "paper60": World(physics="kbt", test_length=60.0),
    "9robots-rest": World(physics="kbt", grid_cols=3, grid_rows=3, test_length=40.0, restitution=0.2,
                          linear_bias=0.01, angular_bias=0.05),
    "kilobox": World(physics="kbt", test_length=40.0, **PRESETS["kilobox"].overrides),
    "poses": World(physics="kbt", grid_cols=2, grid_rows=1, test_length=30.0,
                   start_poses=((0.3, 0.2, 1.0), (-0.4, 0.1, -2.0))),
}


@pytest.mark.parametrize("world", sorted(WORLDS))
@pytest.mark.parametrize("path", TREES)
def test_runs_drawn_in_the_core_equal_runs_fed_numpys_draws(path, world):
    tree, w = read_tree(path), WORLDS[world]
    for seed, run in [(7, 0), (2**32 + 5, 13)]:
        rec = w.kilotick == 0
        a = native.run(tree, w, seed, run, record=rec)
        ka = result_key(a)
        b = native.run_fed(tree, w, seed, run, record=rec)
        assert ka == result_key(b)
        if rec:
            assert result_key(native.run(tree, w, seed, run))[:5] == ka[:5]


PROBE = """
import sys
import kbt.sim
from kbt.sim import World, simulate, evaluate
from kbt.io import read_tree
w = World(physics="kbt", test_length=5.0, runs=2)
res = simulate(read_tree("trees/paper_fig5.bt"), w, seed=3)
f = evaluate(read_tree("trees/paper_fig5.bt"), w, seed=3)
print(len(res), f, "numpy" in sys.modules, sorted(m for m in sys.modules if m.startswith("numpy"))[:3])
"""


def test_a_plain_kbt_physics_simulation_imports_no_numpy():
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, timeout=120)
    n, _, imported, _ = r.stdout.split(" ", 3)
    assert n == "2" and imported == "False", r.stdout + r.stderr


def test_recording_kilobox_runs_is_still_refused():
    from kbt.errors import UsageError

    with pytest.raises(UsageError, match="kilotick"):
        native.run(FIG5, WORLDS["kilobox"], 0, 0, record=True)


def test_the_portable_128_bit_arithmetic_draws_the_same(tmp_path):
    # krng.c without __int128 (-DKRNG_NO_INT128): the 64-bit-halves LCG and Lemire multiply
    out = tmp_path / "ksim-portable.so"
    cmd = [native._compiler(), *native.FLAGS, "-DKRNG_NO_INT128", "-I", native.RUNTIME,
           *map(str, native.SOURCES), "-o", str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    mp = pytest.MonkeyPatch()
    mp.setattr(native, "_library_path", lambda: out)
    lib = native.library.__wrapped__()
    mp.setattr(native, "library", lambda: lib)
    try:
        ops = [(0, 50, 0), (1, 9, 0), (4, 30, 2**40 + 7), (4, 30, 2**63 + 11), (6, 5000, 0), (5, 500, 0)]
        for seed, run in [(0, 0), (2**32 + 1, 9), (2**90, 2**40)]:
            got, _ = fill(seed, run, ops)
            assert got == numpy_draws(seed, run, ops)
    finally:
        mp.undo()


def test_worlds_differing_only_in_clock_parameters_share_all_other_draws():
    # the clocks draw after the noise: the kilobox world with another clock spread moves no other draw
    w = dataclasses.replace(WORLDS["kilobox"], test_length=10.0)
    ops_a = run_draws(5, 1, w)
    a, _ = fill(5, 1, ops_a)
    b, _ = fill(5, 1, ops_a[:-2])
    assert a[:len(b)] == b


@settings(max_examples=300, deadline=None)
@given(xs=st.one_of(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=300),
    st.lists(st.floats(-1e6, 1e6, allow_subnormal=True), min_size=1, max_size=40),
    st.integers(1, 5000).map(lambda n: [((i * 2654435761) % 1000003) / 997.0 for i in range(n)]),
))
def test_evaluates_mean_is_np_means_float(xs):
    from kbt.sim.engine import mean

    assert struct.pack("<d", mean(xs)) == struct.pack("<d", float(np.mean(xs)))


def first_uint32(seed: int) -> int:
    return int(np.random.default_rng(np.random.SeedSequence([seed, 0])).integers(0, 2**32, dtype=np.uint32))


def lemire_boundaries():
    """(seed, range) pairs whose first 32-bit draw u lands exactly on Lemire's rejection threshold
    t = 2^32 mod range (the low word u x range mod 2^32 equals t: accepted) or one below it
    (rejected, drawn again): found by number theory, since a random test meets them once in 2^32."""
    out = []
    # range 3 x 2^30 (> 2^31, so t = 2^32 - range): u x range = t (mod 2^32) iff 4 | u + 1
    s = next(s for s in range(10_000) if (first_uint32(s) + 1) % 4 == 0)
    out.append((s, 3 * 2**30, 0))
    # t - 1: (u + 1) x range = -1 (mod 2^32), solvable for even u; the range must exceed 2^31
    for s in range(10_000):
        u = first_uint32(s)
        if u % 2 == 0:
            e = -pow(u + 1, -1, 2**32) % 2**32
            if 2**31 < e < 2**32 - 1:
                out.append((s, e, -1))
                break
    return out


@pytest.mark.parametrize("seed,excl,offset", lemire_boundaries())
def test_lemire_at_its_rejection_threshold(seed, excl, offset):
    u = first_uint32(seed)
    assert (u * excl) % 2**32 - 2**32 % excl == offset  # the case is what it claims to be
    ops = [(4, 3, excl - 1)]
    got, _ = fill(seed, 0, ops)
    assert got == numpy_draws(seed, 0, ops)


# ---- every table entry's fast-path boundary, on crafted generator states ----

PCG_MUL = 0x2360ED051FC65DA44385DF649FCCF645
PCG_INC = (0x9E3779B97F4A7C15F39CC0605CEDC835 << 1 | 1) % 2**128


def state_before(v: int, hi: int = 0x0123456789ABCDEF) -> int:
    """A PCG64 state whose next 64-bit output (with PCG_INC) is v: the stepped state's
    XSL-RR output inverted for a chosen high word, then the step undone."""
    rot = hi >> 58
    x = ((v << rot) | (v >> (64 - rot))) & (2**64 - 1) if rot else v
    stepped = (hi << 64) | (x ^ hi)
    return (stepped - PCG_INC) * pow(PCG_MUL, -1, 2**128) % 2**128


def numpy_from_state(s: int) -> np.random.Generator:
    bg = np.random.PCG64()
    bg.state = {"bit_generator": "PCG64", "state": {"state": s, "inc": PCG_INC}, "has_uint32": 0, "uinteger": 0}
    return np.random.Generator(bg)


def test_crafted_states_give_the_wanted_output():
    for v in (0, 1, 2**63, 2**64 - 1, 0xDEADBEEFCAFEF00D):
        assert int(numpy_from_state(state_before(v)).bit_generator.random_raw()) == v


def fill_state(s: int, ops):
    return native.rng_fill(0, 0, ops, state=(s >> 64, s % 2**64, PCG_INC >> 64, PCG_INC % 2**64))


def boundary_draws(bits: int):
    """For each strip, the draws whose magnitude sits just below, on and just above its ki
    (read back from the core's tables), for both signs: (strip, raw draw)."""
    ki = native.zig_table("ki_d" if bits == 52 else "ki_f")
    out = []
    for strip in range(256):
        for mag in {max(ki[strip] - 1, 0), ki[strip], min(ki[strip] + 1, 2**bits - 1), 2**bits - 1}:
            for sign in (0, 1):
                if bits == 52:
                    out.append((strip, (mag << 9) | (sign << 8) | strip))  # r = e3 n52 s1 b8
                else:
                    out.append((strip, (mag << 9) | (sign << 8) | strip))  # r = n23 s1 b8
    return out


def test_double_normals_at_every_strips_boundary_equal_numpys():
    # a magnitude just below ki returns mag x wi at once; at ki it goes to the wedge (or the
    # tail): so each strip's ki and wi are compared with numpy's exactly, not in distribution
    for strip, raw in boundary_draws(52):
        s = state_before(raw)
        want = numpy_from_state(s).standard_normal(3)
        got, _ = fill_state(s, [(5, 3, 0)])
        assert got == [int(v) for v in want.view(np.uint64)], (strip, hex(raw))


def test_float_normals_at_every_strips_boundary_equal_numpys():
    for strip, raw in boundary_draws(23):
        s = state_before(raw)  # the low half is the first 32-bit draw
        want = numpy_from_state(s).standard_normal(3, dtype=np.float32)
        got, _ = fill_state(s, [(6, 3, 0)])
        assert got == [int(v) for v in want.view(np.uint32)], (strip, hex(raw))


def states_for(v1: int, v2: int):
    """A (state, increment) whose next two 64-bit outputs are v1 then v2 (the increment is free,
    so the second stepped state can be chosen too)."""
    def stepped_for(v, hi):
        rot = hi >> 58
        x = ((v << rot) | (v >> (64 - rot))) & (2**64 - 1) if rot else v
        return (hi << 64) | (x ^ hi)

    s1 = stepped_for(v1, 0x0123456789ABCDEF)
    for hi in range(0x5555555555555555, 0x5555555555555555 + 64):
        s2 = stepped_for(v2, hi)
        inc = (s2 - s1 * PCG_MUL) % 2**128
        if inc % 2:
            break
    s0 = (s1 - inc) * pow(PCG_MUL, -1, 2**128) % 2**128
    return s0, inc


def numpy_at(s: int, inc: int) -> np.random.Generator:
    bg = np.random.PCG64()
    bg.state = {"bit_generator": "PCG64", "state": {"state": s, "inc": inc}, "has_uint32": 0, "uinteger": 0}
    return np.random.Generator(bg)


def wedge_cases(bits: int):
    """Per wedge strip, the uniform draws on either side of the accept/reject edge
    (fi[i-1] - fi[i]) u + fi[i] < f(x) for x just outside the fast path, computed from the
    core's own tables: a fi entry an ulp away from numpy's moves that edge."""
    import math

    ki = native.zig_table("ki_d" if bits == 52 else "ki_f")
    wi = [float.fromhex(t) for t in _table_text("kz_wi_d" if bits == 52 else "kz_wi_f")]
    fi = [float.fromhex(t) for t in _table_text("kz_fi_d" if bits == 52 else "kz_fi_f")]
    f32 = (lambda v: v) if bits == 52 else (lambda v: struct.unpack("<f", struct.pack("<f", v))[0])
    ubits = 53 if bits == 52 else 24
    out = []
    for strip in range(1, 256):
        top = 2**bits - 1
        for mag in sorted({ki[strip], ki[strip] + 1, (ki[strip] + top) // 2, (ki[strip] + 3 * top) // 4, top}):
            x = f32(mag * wi[strip])
            target = math.exp(-0.5 * x * x)
            lo, hi = 0, 2**ubits - 1  # smallest k whose left side is >= target
            while lo < hi:
                mid = (lo + hi) // 2
                lhs = f32(f32(f32(fi[strip - 1] - fi[strip]) * f32(mid / 2**ubits)) + fi[strip])
                if lhs >= target:
                    hi = mid
                else:
                    lo = mid + 1
            for k in (lo - 1, lo):
                if 0 <= k < 2**ubits:
                    out.append((strip, (mag << 9) | strip, k))
    return out


def _table_text(name: str) -> list[str]:
    from pathlib import Path

    text = (Path(native.HERE) / "csim" / "kzig.h").read_text()
    body = text.split(f"{name}[256] = {{")[1].split("};")[0]
    return [t.strip().rstrip("f") for t in body.replace("\n", " ").split(",") if t.strip()]


def test_double_wedges_at_their_accept_edge_equal_numpys():
    for strip, raw, k in wedge_cases(52):
        s, inc = states_for(raw, k << 11)
        want = numpy_at(s, inc).standard_normal(2)
        got, _ = native.rng_fill(0, 0, [(5, 2, 0)], state=(s >> 64, s % 2**64, inc >> 64, inc % 2**64))
        assert got == [int(v) for v in want.view(np.uint64)], (strip, k)


def test_float_wedges_at_their_accept_edge_equal_numpys():
    for strip, raw, k in wedge_cases(23):
        v = ((k << 8) << 32) | raw  # low half the strip draw, high half (buffered) the uniform
        s = state_before(v)
        want = numpy_from_state(s).standard_normal(2, dtype=np.float32)
        got, _ = fill_state(s, [(6, 2, 0)])
        assert got == [int(v) for v in want.view(np.uint32)], (strip, k)


@pytest.mark.parametrize("bits", [52, 23])
def test_the_tails_on_crafted_states_equal_numpys(bits):
    # 3000 draws in the base strip beyond its ki (the tail), each followed by another stream
    # (another high word of the crafted state): the tail's log1p arithmetic, value for value
    ki0 = native.zig_table("ki_d" if bits == 52 else "ki_f")[0]
    rnd = np.random.default_rng(99)
    tails = 0
    for case in range(3000):
        mag = int(rnd.integers(ki0, 2**bits))
        raw = (mag << 9) | (int(rnd.integers(0, 2)) << 8)
        s = state_before(raw, hi=int(rnd.integers(0, 2**63)) * 2 + 1)
        g = numpy_from_state(s)
        want = g.standard_normal(2) if bits == 52 else g.standard_normal(2, dtype=np.float32)
        got, branches = fill_state(s, [(5 if bits == 52 else 6, 2, 0)])
        assert got == [int(v) for v in want.view(np.uint64 if bits == 52 else np.uint32)], case
        tails += branches[0 if bits == 52 else 2]
    assert tails >= 3000

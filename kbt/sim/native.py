"""kbt's own simulator core (world parameter `physics = "kbt"`), in C, loaded with ctypes.

The sources are kbt/sim/csim/ksim.c (physics, sensing, messages, motion) and
kbt/runtime/bt.c (the tree, ticked over its memory image from kbt.encode).
They are compiled on first use with the system C compiler into a per-user
cache directory (`$KBT_CACHE_DIR`, else `$XDG_CACHE_HOME/kbt`, else
`~/.cache/kbt`), under a name keyed by a hash of the sources, the flags and
the compiler, and moved into place atomically, so concurrent processes never
load a half-written library.  The flags keep IEEE semantics
(`-O2 -std=c99 -ffp-contract=off`, no -ffast-math): a run's result is the
same bit for bit wherever it runs on the same platform.

A run is one C call (`run`): run i of (tree, world, seed) draws its start
headings, control phases, motion biases, per-step motion noise and event key
as the pymunk engine draws them from `kbt.sim.engine.run_rng(seed, i)`, so the
two engines start every run alike and differ only in their physics.  The core
draws them itself (kbt/sim/csim/krng.c: numpy's SeedSequence, PCG64 and
ziggurat, bit for bit), each step's noise as the step comes, so a run without
records needs no numpy at all; `run_fed` passes numpy's draws in instead (the
same results: the tests hold the two paths together).

`Arena` steps the physics of one arena alone, for controllers that are not
kbt trees (a robot's firmware, say).
"""

from __future__ import annotations

import _thread  # (threading.Lock, without threading: 1 ms of a plain `kbt sim`'s start-up)
import ctypes
import functools
import math
import os
import sys

from ..cache import cache_dir, cache_folder, remembered_digest, sha256
from ..errors import UsageError
from ..nodes import N_ENTRIES, Node, Prob, walk
from .world import World

# Paths as strings (os.path): pathlib, with urllib.parse, is 7 ms of a plain `kbt sim`'s start-up.
HERE = os.path.dirname(os.path.realpath(__file__))
RUNTIME = os.path.join(os.path.dirname(HERE), "runtime")
SOURCES = [os.path.join(HERE, "csim", "ksim.c"), os.path.join(HERE, "csim", "krng.c"), os.path.join(RUNTIME, "bt.c")]
HEADERS = [os.path.join(HERE, "csim", "ksim.h"), os.path.join(HERE, "csim", "krng.h"),
           os.path.join(HERE, "csim", "kzig.h"), os.path.join(RUNTIME, "bt.h")]
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-strict-aliasing", "-fPIC", "-shared"]

# ksim.h's parameter indices
(P_HALF_W, P_HALF_H, P_RADIUS, P_DT, P_SLOP, P_BIAS_COEF, P_ITERS, P_MU_RR, P_MU_RW,
 P_INERTIA, P_DAMP, P_CELL,
 P_NEST2, P_FOOD2, P_RANGE2, P_RECEPT, P_HOP_LIMIT, P_FAR, P_SENSE_RATIO,
 P_FWD, P_TURN, P_TURN_FWD, P_OFFSET, P_SIG_V, P_SIG_W,
 P_TICK_STEPS, P_MSG_STEPS, P_MEDIAN, P_SMOOTH, P_N_STEPS,
 P_KILOTICK, P_CTRL_KT, P_SENSE_KT, P_MSG_PERIOD, P_MAJORITY, P_INIT_DENS, P_DIST_RES, P_TIES_FIRST,
 P_KEEP_HOPS, P_RESTITUTION, P_REST_THRESHOLD, P_LIN_BIAS, P_ANG_BIAS, P_CLOCK_SD, P_CLOCK_OFFSET,
 P_COUNT) = range(46)

# pymunk's default Space.collision_bias: Chipmunk's cpfpow(1.0f - 0.1f, 60.0f), the
# fraction of overlap left after one second (the single-precision 0.1f is Chipmunk's).
COLLISION_BIAS = (1.0 - ctypes.c_float(0.1).value) ** 60

# kilobox's Box2D applies restitution only above this approach speed (its b2Settings.h
# b2_velocityThreshold, 0.01 m/s; stock Box2D's is 1 m/s).
REST_THRESHOLD = 0.01

_lock = _thread.allocate_lock()
last_contacts = 0  # contacts solved, summed over the steps, in the last `run` (benchmarks)
last_receptions = 0  # messages received (a send heard by one robot), in the last `run` (benchmarks)  # bt.c keeps the tick in progress in file-scope variables


class _Records(ctypes.Structure):
    _fields_ = [("rec_f", ctypes.c_void_p), ("rec_i", ctypes.c_void_p), ("rec_bb", ctypes.c_void_p),
                ("rec_draws", ctypes.c_void_p)]


def _which(cmd: str) -> str | None:
    """shutil.which(cmd), without importing shutil (with bz2 and lzma: 4 ms of a plain `kbt sim`'s start-up,
    which looks for the compiler to name its core); shutil's own on Windows (PATHEXT, the current folder)."""
    if sys.platform == "win32":
        import shutil

        return shutil.which(cmd)

    def runnable(name: str) -> bool:  # (shutil's _access_check)
        return os.path.exists(name) and os.access(name, os.F_OK | os.X_OK) and not os.path.isdir(name)

    if os.path.dirname(cmd):
        return cmd if runnable(cmd) else None
    path = os.environ.get("PATH", None)
    if path is None:
        try:
            path = os.confstr("CS_PATH")
        except (AttributeError, ValueError):
            path = os.defpath
    if not path:  # (PATH='' finds nothing; PATH=':' looks in the current folder)
        return None
    seen = set()
    for folder in os.fsdecode(path).split(os.pathsep):
        if folder not in seen:
            seen.add(folder)
            name = os.path.join(folder, cmd)
            if runnable(name):
                return name
    return None


def _find_compiler() -> str | None:
    cc = os.environ.get("CC") or _which("cc") or _which("gcc")
    return _which(cc) if cc else None


def _compiler() -> str:
    cc = _find_compiler()
    if not cc:
        raise UsageError("kbt's simulator needs a C compiler to build its core on first use: install gcc "
                         "(e.g. apt-get install gcc), or set CC, or use the world parameter physics = \"pymunk\"")
    return cc


def _compiler_identity(cc: str | None = None) -> str:
    """$CC, and the compiler's file (the link followed) with its size and modification time: a new
    compiler (an upgrade, another CC) is another core."""
    cc = cc or _find_compiler()
    if cc is None:
        return f"{os.environ.get('CC', '')}\0(no compiler)"
    real = os.path.realpath(cc)
    try:
        st = os.stat(real)
    except OSError:
        return f"{os.environ.get('CC', '')}\0{real}"
    return f"{os.environ.get('CC', '')}\0{real}\0{st.st_size}\0{st.st_mtime_ns}"


def _machine() -> str:
    # platform.machine() without importing platform (3.5 ms of start-up): it is os.uname()'s machine
    if hasattr(os, "uname"):
        return os.uname().machine
    import platform

    return platform.machine()


def core_key() -> str:
    """The hex digest the core's cache entry is named by: its sources, the flags, the compiler, the platform.

    Remembered by the sources' stat (kbt.cache.remembered_digest), so a start need not read and hash them."""
    cc = _find_compiler()  # (a PATH search: once)
    extra = "\0".join((" ".join(FLAGS), _compiler_identity(cc), _machine(), sys.platform, _pgo_mark(cc)))

    def compute() -> str:
        h = sha256()
        for p in SOURCES + HEADERS:
            with open(p, "rb") as f:
                h.update(os.path.basename(p).encode() + b"\0" + f.read() + b"\0")
        h.update(extra.encode())
        return h.hexdigest()

    return remembered_digest(SOURCES + HEADERS, extra, compute)


# Profile-guided optimisation.  With GCC the core is built twice: once instrumented, which then runs a
# short training workload (`_train`, in a child process, so that its profile is written when the child
# exits), and again with that profile (-fprofile-use).  The profile changes only how the code is laid
# out, inlined and unrolled, never an operation on a value (no -ffast-math; FLAGS' -ffp-contract=off
# holds in both builds), so the results are those of the plain build bit for bit:
# tests/test_csim_layout.py holds this core to plain reference builds.  KBT_PGO=0, another compiler
# (clang's profiles need llvm-profdata) or any failure of the instrumented build or of its training
# gives the plain build.
PGO_FLAGS = ["-fprofile-use", "-fprofile-partial-training", "-Wno-missing-profile"]
TRAIN_VERSION = "1"  # bump when _train's workload changes: another workload, another core


def _pgo_wanted(cc: str | None) -> bool:
    if os.environ.get("KBT_PGO", "1") == "0" or not cc:
        return False
    name = os.path.basename(os.path.realpath(cc))
    return "gcc" in name and "clang" not in name


def _pgo_mark(cc: str | None) -> str:
    return f"pgo{TRAIN_VERSION}" if _pgo_wanted(cc) else "plain"


def _compile(cc: str, extra: list[str], out: str) -> None:
    import subprocess

    cmd = [cc, *FLAGS, *extra, "-I", RUNTIME, *map(str, SOURCES), "-o", out, "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        first = (done.stderr.strip().splitlines() or ["(no message)"])[0]
        raise UsageError(f"building kbt's simulator core failed ({cc}): {first}")


def _build(cc: str, out: str, folder: str) -> None:
    """The core, compiled into `out`: profile-guided where `_pgo_wanted`, else plain."""
    if not _pgo_wanted(cc):
        _compile(cc, [], out)
        return
    import shutil
    import subprocess
    import tempfile

    work = tempfile.mkdtemp(prefix=".ksim-pgo-", dir=folder)  # this build's own: builds may run at once
    try:
        # Both stages write the same file: GCC names a profile after its object's output path.
        stage = os.path.join(work, "ksim.so")
        prof = [f"-fprofile-dir={work}"]
        try:
            _compile(cc, ["-fprofile-generate", "-fprofile-update=single", *prof], stage)
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
            code = "import sys; from kbt.sim import native; native._train(sys.argv[1])"
            done = subprocess.run([sys.executable, "-c", code, stage], env=env, capture_output=True, timeout=600,
                                  check=False)
            trained = done.returncode == 0 and any(f.endswith(".gcda") for _, _, fs in os.walk(work) for f in fs)
            if trained:
                _compile(cc, [*PGO_FLAGS, *prof], stage)
                os.replace(stage, out)
                return
        except (UsageError, OSError, subprocess.SubprocessError):
            pass
        _compile(cc, [], out)
    finally:
        shutil.rmtree(work, ignore_errors=True)


# The training tree: the paper's Fig 5 (trees/paper_fig5.bt), beside random trees for the nodes it lacks.
_TRAIN_TREE = ("selm3(seqm2(ifgevar(send_signal, detected_food), mf()), seqm3(seqm3(ml(), "
               "ifgevar(delta_dist_food, scratchpad), mf()), ifgevar(delta_dist_food, scratchpad), "
               "seqm2(seqm3(seqm3(ml(), ifgevar(delta_dist_nest, delta_dist_nest), mf()), "
               "ifgevar(delta_dist_food, send_signal), mf()), mf())), seqm3(ml(), repeat(5, "
               "ifltcon(delta_dist_nest, -0.05853)), ml()))")


def _train(path: str) -> None:
    """The profile-guided build's training workload, run on the instrumented core at `path`: the
    benchmark's worlds (the paper's 25 robots, a 1024-robot crowd) and the other paths of the core
    (recording, kilobox's clocks and deduplicated messages, restitution), about a second."""
    import random

    from ..parse import parse_tree
    from ..randtree import random_tree
    from .presets import PRESETS

    global _library_path
    _library_path = lambda: path  # this child process's core: the instrumented one
    fig5 = parse_tree(_TRAIN_TREE)
    rng = random.Random(1)
    others = [random_tree(rng, max_depth=5) for _ in range(2)]
    paper = World(physics="kbt")
    for i in range(3):
        run(fig5, paper, 1, i)
    run(fig5, paper, 1, 3, record=True)
    for t in others:
        run(t, World(physics="kbt", test_length=100.0), 2, 0)
    run(fig5, World(physics="kbt", grid_cols=32, grid_rows=32, test_length=20.0), 3, 0)
    run(fig5, World(physics="kbt", **PRESETS["kilobox"].overrides, test_length=100.0), 4, 0)
    run(fig5, World(physics="kbt", grid_cols=10, grid_rows=10, test_length=30.0, restitution=0.2,
                    distance_resolution=0.001, gradient_ties="first"), 5, 0)


def _library_path() -> str:
    # (No compiler is needed unless the core must be built.)
    name = f"ksim-{core_key()[:16]}.so"
    cached = os.path.join(cache_folder(), name)
    if os.path.exists(cached):
        return cached
    import tempfile

    user = os.getuid() if hasattr(os, "getuid") else 0
    folders = (cache_folder(), os.path.join(tempfile.gettempdir(), f"kbt-{user}"))
    for folder in folders:
        if os.path.exists(os.path.join(folder, name)):
            return os.path.join(folder, name)
    cc = _compiler()
    for folder in folders:
        target = os.path.join(folder, name)
        try:
            os.makedirs(folder, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".ksim-", suffix=".so", dir=folder)
        except OSError:
            continue
        os.close(fd)
        try:
            _build(cc, tmp, folder)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return target
    raise UsageError(f"no writable cache directory for kbt's simulator core (tried {cache_dir()}); set KBT_CACHE_DIR")


@functools.cache
def library() -> ctypes.CDLL:
    """The compiled core (built on first use, then loaded from the cache)."""
    lib = ctypes.CDLL(str(_library_path()))
    P = ctypes.POINTER
    d, i32, u8 = P(ctypes.c_double), P(ctypes.c_int32), P(ctypes.c_uint8)
    lib.ksim_run.argtypes = [d, ctypes.c_int, d, d, i32, d, d, P(ctypes.c_float), ctypes.c_uint64, u8,
                             ctypes.c_int,
                             i32, ctypes.c_int, P(ctypes.c_int64), P(_Records)]
    lib.ksim_run.restype = ctypes.c_int
    lib.ksim_run_seeded.argtypes = [d, ctypes.c_int, d, d, P(ctypes.c_uint32), ctypes.c_int, ctypes.c_char_p,
                                    ctypes.c_int, i32, ctypes.c_int, P(ctypes.c_int64), P(_Records)]
    lib.ksim_run_seeded.restype = ctypes.c_int
    lib.ksim_rng_fill.argtypes = [P(ctypes.c_uint32), ctypes.c_int, P(ctypes.c_uint64), P(ctypes.c_int64),
                                  ctypes.c_int, d, P(ctypes.c_uint64), P(ctypes.c_int64)]
    lib.ksim_rng_fill.restype = ctypes.c_int
    lib.ksim_zig_table.argtypes = [ctypes.c_int, P(ctypes.c_uint64)]
    lib.ksim_zig_table.restype = ctypes.c_int
    lib.ksim_arena_new.argtypes = [d, ctypes.c_int, d, d]
    lib.ksim_arena_new.restype = ctypes.c_void_p
    lib.ksim_arena_step.argtypes = [ctypes.c_void_p, d]
    lib.ksim_arena_get.argtypes = [ctypes.c_void_p, d]
    lib.ksim_arena_contacts.argtypes = [ctypes.c_void_p]
    lib.ksim_arena_contacts.restype = ctypes.c_int
    lib.ksim_arena_quad_contacts.argtypes = [ctypes.c_void_p]
    lib.ksim_arena_quad_contacts.restype = ctypes.c_int64
    lib.ksim_arena_free.argtypes = [ctypes.c_void_p]
    return lib


def _ptr(a, t):
    return a.ctypes.data_as(ctypes.POINTER(t))


def params(w: World) -> ctypes.Array:
    """The world's constants as ksim.h's P_* array (a ctypes array of doubles)."""
    from .engine import robot_moment, shape_frictions

    P = (ctypes.c_double * P_COUNT)()
    robot_f, wall_f = shape_frictions(w)
    # Walls of radius wall_radius touch a disc exactly where bare walls that much further in would.
    P[P_HALF_W], P[P_HALF_H] = w.arena_width / 2 - w.wall_radius, w.arena_height / 2 - w.wall_radius
    P[P_RADIUS] = w.robot_radius
    P[P_DT] = w.dt
    P[P_SLOP] = w.collision_slop
    P[P_BIAS_COEF] = 1.0 - COLLISION_BIAS**w.dt
    P[P_ITERS] = w.solver_iterations
    P[P_MU_RR], P[P_MU_RW] = robot_f * robot_f, robot_f * wall_f  # pymunk multiplies the shapes' frictions
    P[P_INERTIA] = robot_moment(w)
    P[P_DAMP] = w.velocity_damping
    # The message grid: cells a message range wide, and at most about 4M of them (contacts have
    # their own grid, cells a diameter wide).
    cell = w.message_range
    cell = max(cell, math.sqrt(w.arena_width * w.arena_height / 4e6))
    P[P_CELL] = cell
    P[P_NEST2], P[P_FOOD2] = w.nest_radius**2, w.food_radius**2
    P[P_RANGE2] = w.message_range**2
    P[P_RECEPT] = w.reception_prob
    P[P_HOP_LIMIT] = w.hop_limit
    P[P_FAR] = w.far_distance
    P[P_SENSE_RATIO] = w.physics_rate / w.sensing_rate
    P[P_FWD], P[P_TURN], P[P_TURN_FWD] = w.forward_speed, w.turn_speed, w.turn_forward_speed
    P[P_OFFSET] = w.turn_centre_offset
    P[P_SIG_V], P[P_SIG_W] = w.linear_noise, w.angular_noise
    P[P_TICK_STEPS], P[P_MSG_STEPS] = w.tick_steps, w.message_steps
    P[P_MEDIAN], P[P_SMOOTH] = w.median_window, w.smoothing_window
    P[P_N_STEPS] = w.n_steps
    # kilobox's model (benchmarks/KILOBOX.md); zeros keep the paper's.
    P[P_KILOTICK] = w.kilotick
    P[P_CTRL_KT], P[P_SENSE_KT] = w.control_kiloticks, w.sensing_kiloticks
    P[P_MSG_PERIOD] = 1.0 / w.message_rate
    P[P_MAJORITY] = 1.0 if w.region_filter == "majority" else 0.0
    P[P_INIT_DENS] = w.initial_density / 1000.0  # blackboard units
    P[P_DIST_RES] = w.distance_resolution
    P[P_TIES_FIRST] = 1.0 if w.gradient_ties == "first" else 0.0
    P[P_KEEP_HOPS] = 1.0 if w.hops_without_messages == "keep" else 0.0
    P[P_RESTITUTION] = w.restitution
    P[P_REST_THRESHOLD] = REST_THRESHOLD
    P[P_LIN_BIAS], P[P_ANG_BIAS] = w.linear_bias, w.angular_bias
    P[P_CLOCK_SD], P[P_CLOCK_OFFSET] = w.clock_rate_sd, w.clock_offset
    return P


def _tree_image(tree: Node) -> tuple[bytes, ctypes.Array, int, float]:
    """The tree's memory image, the draw stream of each byte offset (int32s), the stream count, and k.

    Remembered by the tree and its probm tags: a tree equals another with other tags (Prob.tag takes
    no part in ==), and the draw streams are the tags'.  The last tree's, by identity (each run of a
    batch asks again): without walking it for its tags."""
    global _last_image
    last = _last_image  # (one tuple, replaced whole: threads see a tree and its own image)
    if last[0] is tree:
        return last[1]
    image = _tree_image_of(tree, tuple(n.tag for n in walk(tree) if isinstance(n, Prob)))
    _last_image = (tree, image)
    return image


_last_image: tuple = (None, None)  # (tree, its _tree_image) (frozen: the same object, the same tags)


@functools.lru_cache(maxsize=64)
def _tree_image_of(tree: Node, tags: tuple) -> tuple[bytes, ctypes.Array, int, float]:
    from ..resources import resources

    cache = sys.modules.get("kbt.treecache")  # (not loaded: no tree was read from it)
    known = cache.image_of(tree) if cache is not None else None  # a tree read from it: its entry holds the image
    if known is not None:
        image, offs = known
    else:
        from ..encode import ImageError, encode, probm_offsets

        try:
            image = encode(tree)
        except ImageError as err:
            raise UsageError(f"the tree has no C memory image, which physics = \"kbt\" ticks: {err}") from None
        offs = probm_offsets(tree)
    key_of = (ctypes.c_int32 * max(len(image), 1))(*([-1] * len(image)))
    for off, k in offs.items():
        key_of[off] = k
    return image, key_of, (max(offs.values()) + 1 if offs else 0), resources(tree).k


def seed_words(seed: int, run_index: int) -> list[int]:
    """SeedSequence([seed, run_index])'s entropy words: each integer in 32-bit words, lowest first."""
    out = []
    for v in (int(seed), int(run_index)):
        if v < 0:
            raise ValueError("expected non-negative integer")
        out.append(v & 0xFFFFFFFF)
        v >>= 32
        while v:
            out.append(v & 0xFFFFFFFF)
            v >>= 32
    return out


def rng_fill(seed: int, run_index: int, ops, state=None) -> tuple[list[int], list[int]]:
    """The core's stream of run `run_index` under `seed` (tests): `ops` is a list of (kind, count,
    arg) or (kind, count, arg, low, range) (ksim.h's ksim_rng_fill); the draws (as 64-bit
    patterns: doubles' and floats' bits) and the ziggurat branch counts of the call.  state:
    (state high, state low, increment high, increment low) to start from instead."""
    words = seed_words(seed, run_index)
    ent = (ctypes.c_uint32 * len(words))(*words)
    flat, args = [], []
    for op in ops:
        flat += [int(op[0]), int(op[1]), int(op[2]) if int(op[2]) < 2**63 else int(op[2]) - 2**64]
        args += [float(op[3]), float(op[4])] if len(op) > 3 else [0.0, 0.0]
    total = sum(int(op[1]) for op in ops)
    o = (ctypes.c_int64 * max(len(flat), 1))(*flat)
    a = (ctypes.c_double * max(len(args), 1))(*args)
    out = (ctypes.c_uint64 * max(total, 1))()
    br = (ctypes.c_int64 * 4)()
    with _lock:
        st = (ctypes.c_uint64 * 4)(*state) if state is not None else None
        k = library().ksim_rng_fill(ent, len(words), st, o, len(ops), a, out, br)
    if k != total:
        raise ValueError("bad ops")
    return list(out)[:total], list(br)


def zig_table(name: str) -> list[int]:
    """The core's ziggurat table `name` ("ki_d" or "ki_f"), read back (tests)."""
    out = (ctypes.c_uint64 * 256)()
    if library().ksim_zig_table({"ki_d": 0, "ki_f": 1}[name], out) != 256:
        raise ValueError(name)
    return list(out)


def _doubles(values) -> ctypes.Array:
    values = list(values)
    return (ctypes.c_double * max(len(values), 1))(*values)


def _check(status: int) -> None:
    if status == 1:
        raise UsageError("the tree's memory image failed bt_init")
    if status != 0:
        raise MemoryError("kbt's simulator core ran out of memory")


def _records(w: World, n_keys: int):
    import numpy as np

    n_ticks = -(-w.n_steps // w.tick_steps)
    n = w.n_robots
    arrays = (np.zeros((n_ticks, n, 4)), np.zeros((n_ticks, n, 2), dtype=np.int8),
              np.zeros((n_ticks, n, N_ENTRIES), dtype=np.float32), np.zeros((n_ticks, n, n_keys), dtype=np.float32))
    recs = _Records(arrays[0].ctypes.data, arrays[1].ctypes.data, arrays[2].ctypes.data,
                    arrays[3].ctypes.data if n_keys else None)
    return arrays, recs


def _result(tree: Node, w: World, run_index: int, counts, k: float, arrays):
    from .engine import RunResult, Trajectory

    traj = None
    if arrays is not None:
        rec_f, rec_i, rec_bb, rec_draws = arrays
        traj = Trajectory(rec_f[..., 0].copy(), rec_f[..., 1].copy(), rec_f[..., 2].copy(), rec_f[..., 3].copy(),
                          rec_i[..., 0].copy(), rec_i[..., 1].copy(), rec_bb, rec_draws)
    food, pickups = int(counts[0]), int(counts[1])
    global last_contacts, last_receptions
    last_contacts, last_receptions = int(counts[2]), int(counts[3])
    return RunResult(run_index, food, pickups, k * food / w.food_max, traj)


def run(tree: Node, world: World, seed: int, run_index: int, record: bool = False):
    """Simulate run `run_index` of `tree` in `world` under `seed`: its `RunResult`.

    Every draw is made in the core (numpy is imported only to hold the records)."""
    from .engine import start_positions

    w = world
    n = w.n_robots
    if record and w.kilotick > 0:
        raise UsageError("recording (--record, --trails) is not supported with kilotick > 0 yet: robots "
                         "tick at their own clocks")
    words = seed_words(seed, run_index)
    ent = (ctypes.c_uint32 * len(words))(*words)
    heading = None
    if w.start_poses:
        xy = _doubles(c for pose in w.start_poses for c in (float(pose[0]), float(pose[1])))
        heading = _doubles(float(pose[2]) for pose in w.start_poses)
    else:
        xy = _doubles(c for pos in start_positions(w) for c in pos)
    image, key_of, n_keys, k = _tree_image(tree)
    counts = (ctypes.c_int64 * 4)()
    P = params(w)
    arrays, recs = _records(w, n_keys) if record else (None, None)
    lib = library()
    with _lock:
        status = lib.ksim_run_seeded(P, n, xy, heading, ent, len(words), image, len(image), key_of, n_keys, counts,
                                     ctypes.byref(recs) if recs is not None else None)
    _check(status)
    return _result(tree, w, run_index, counts, k, arrays)


def run_fed(tree: Node, world: World, seed: int, run_index: int, record: bool = False):
    """`run` with every draw made by numpy (`kbt.sim.engine.run_rng`) and passed to the core
    (the noise as one (n_steps, n, 2) float32 array): the same result as `run`, the reference
    the tests hold it to."""
    import numpy as np

    from .engine import run_rng, start_positions

    w = world
    n, ts = w.n_robots, w.tick_steps
    rng = run_rng(seed, run_index)
    heading = rng.uniform(-math.pi, math.pi, n)
    phase = rng.integers(0, ts, n).astype(np.int32)
    bias = np.empty((n, 2))
    bias[:, 0] = rng.standard_normal(n) * w.linear_bias
    bias[:, 1] = rng.standard_normal(n) * w.angular_bias
    key = int(rng.integers(0, 2**64, dtype=np.uint64, endpoint=False))
    noise = np.empty((w.n_steps, n, 2), dtype=np.float32)
    rng.standard_normal(out=noise, dtype=np.float32)
    xy = np.ascontiguousarray(start_positions(w), dtype=np.float64)
    # kilobox's parameters draw after everything above, so a run's other draws do not move.
    clock = np.zeros((n, 2))
    if w.kilotick > 0:
        if record:
            raise UsageError("recording (--record, --trails) is not supported with kilotick > 0 yet: robots "
                             "tick at their own clocks")
        clock[:, 0] = 1.0 + rng.standard_normal(n) * w.clock_rate_sd
        clock[:, 1] = rng.uniform(0.0, w.clock_offset, n)
    if w.start_poses:
        poses = np.asarray(w.start_poses, dtype=np.float64)
        xy = np.ascontiguousarray(poses[:, :2])
        heading = np.ascontiguousarray(poses[:, 2])
    image, key_of, n_keys, k = _tree_image(tree)
    img = np.frombuffer(image, dtype=np.uint8)
    counts = (ctypes.c_int64 * 4)()
    P = params(w)
    arrays, recs = _records(w, n_keys) if record else (None, None)
    lib = library()
    with _lock:
        status = lib.ksim_run(P, n, _ptr(xy, ctypes.c_double), _ptr(heading, ctypes.c_double),
                              _ptr(phase, ctypes.c_int32), _ptr(bias, ctypes.c_double),
                              _ptr(clock, ctypes.c_double), _ptr(noise, ctypes.c_float),
                              key, _ptr(img, ctypes.c_uint8), len(image), key_of, n_keys,
                              counts, ctypes.byref(recs) if recs is not None else None)
    _check(status)
    return _result(tree, w, run_index, counts, k, arrays)


class Arena:
    """The physics of one arena of `world` alone: discs driven toward goal velocities.

    `Arena(world, xy, angles)` puts len(xy) robots (discs of the world's
    radius, unit mass, walls and frictions as in a run) at xy (relative to the
    arena centre) with the given angles, at rest.  `step(goal)` pulls robot r
    toward goal[r] = (vx, vy, w), world frame, by the world's drive (a force
    m x velocity_damping x (goal_v - v) and a torque I x velocity_damping x
    (goal_w - w)) and advances one physics step (1 / physics_rate s).
    `state()` is an (n, 6) array of x, y, angle, vx, vy, w; `contacts` the
    number of contacts the last step solved.
    """

    def __init__(self, world: World, xy, angles):
        import numpy as np

        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        angles = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
        if len(angles) != len(xy):
            raise ValueError("one angle per robot")
        self.n = len(xy)
        self._lib = library()
        self._p = params(world)
        self._h = self._lib.ksim_arena_new(self._p, self.n, _ptr(xy, ctypes.c_double),
                                           _ptr(angles, ctypes.c_double))
        if not self._h:
            raise MemoryError("kbt's simulator core ran out of memory")

    def step(self, goal) -> None:
        import numpy as np

        goal = np.ascontiguousarray(goal, dtype=np.float64)
        if goal.shape != (self.n, 3):
            raise ValueError(f"goal must have shape ({self.n}, 3)")
        self._lib.ksim_arena_step(self._h, _ptr(goal, ctypes.c_double))
        if self._lib.ksim_arena_contacts(self._h) < 0:
            raise MemoryError("kbt's simulator core ran out of memory")

    def state(self):
        import numpy as np

        out = np.empty((self.n, 6))
        self._lib.ksim_arena_get(self._h, _ptr(out, ctypes.c_double))
        return out

    @property
    def contacts(self) -> int:
        return self._lib.ksim_arena_contacts(self._h)

    @property
    def quad_contacts(self) -> int:
        """The contacts solved four at a time (AVX2 lanes, in crowds), summed over the steps (tests)."""
        return self._lib.ksim_arena_quad_contacts(self._h)

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._lib.ksim_arena_free(h)

"""kbt's C core against plain builds of itself: the solver's speed-ups change no bit.

ksim.c solves contacts in pairs of lanes (GCC's vector extension), clamps
impulses with SSE2's maxsd, visits contacts in waves (no two of a wave share
a robot) rather than in collide()'s order, and solves two contacts of a wave at
once (one in each lane), and in crowds (128 contacts or more), where the
processor has AVX2, four at once in 256-bit lanes, grouped with a lookahead
over the order; collide() finds contacts among a Verlet list of pairs
(rebuilt when a robot has moved far enough) rather than by walking the cells
around each robot, and sorts each robot's in the walk's order; the message grid
is sorted by cell once, then only the robots that changed cells are moved (the
order within a cell differs from a fresh sort's); with GCC the
default core is also profile-guided.  Each is claimed to compute exactly what
the plain code computes; `-DKSIM_SCALAR -DKSIM_NO_WAVES -DKSIM_NO_LIST` builds
that plain code (scalar solver, MAX by comparison, collide()'s order, the walk
of the cells and the message grid's counting sort at every step),
`-DKSIM_NO_PAIRS` the same waves solved one contact at a time,
`-DKSIM_NO_QUADS` solved two at a time even in crowds, no flag the same code
without the profile, and here the builds run the same crowded worlds: every
state and every run's record must agree bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import subprocess
from pathlib import Path

import numpy as np
import pytest

from kbt.io import read_tree
from kbt.sim import World, native

FIG5 = read_tree("trees/paper_fig5.bt")


# "unguided": the same code without the profile-guided build native.py makes with GCC (its
# profile may change code layout, inlining and unrolling, never an operation on a value).
REFERENCES = {"plain": ["-DKSIM_SCALAR", "-DKSIM_NO_WAVES", "-DKSIM_NO_LIST"], "no-pairs": ["-DKSIM_NO_PAIRS"],
              "no-quads": ["-DKSIM_NO_QUADS"], "unguided": []}
QUAD_MIN = 128  # ksim.c's: steps with fewer contacts solve them in pairs


@pytest.fixture(scope="module", params=sorted(REFERENCES))
def plain(request, tmp_path_factory):
    """The core built with a reference's flags (ctypes-typed like native.library())."""
    out = tmp_path_factory.mktemp("ksim") / f"ksim-{request.param}.so"
    cmd = [native._compiler(), *native.FLAGS, *REFERENCES[request.param], "-I",
           str(Path(native.HERE).parent / "runtime"), *map(str, native.SOURCES), "-o", str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    mp = pytest.MonkeyPatch()
    mp.setattr(native, "_library_path", lambda: out)
    lib = native.library.__wrapped__()
    mp.undo()
    return lib


def with_library(monkeypatch, lib, f):
    monkeypatch.setattr(native, "library", lambda: lib)
    try:
        return f()
    finally:
        monkeypatch.undo()


def crowd_states(world: World, steps: int = 150) -> np.ndarray:
    """A 12 x 12 pile pushed into a corner, spinning: several contacts per robot, walls among them."""
    xy = [(0.6 - 0.034 * c, 0.4 - 0.034 * r) for r in range(12) for c in range(12)]
    rng = np.random.default_rng(3)
    arena = native.Arena(world, xy, rng.uniform(-math.pi, math.pi, len(xy)))
    goal = np.zeros((len(xy), 3))
    out = []
    for k in range(steps):
        goal[:, 0] = 0.02 + rng.normal(0, 0.01, len(xy))
        goal[:, 1] = 0.02 + rng.normal(0, 0.01, len(xy))
        goal[:, 2] = rng.normal(0, 1.0, len(xy))
        arena.step(goal)
        out.append((arena.state(), arena.contacts))
    assert sum(c for _, c in out) > len(xy) * steps  # a crowd indeed: more than a contact per robot and step
    return np.array([s for s, _ in out]), [c for _, c in out]


WORLD = World(physics="kbt", arena_width=1.3, arena_height=0.9)


@pytest.mark.parametrize("world", [WORLD, dataclasses.replace(WORLD, restitution=0.4)], ids=["plain", "restitution"])
def test_a_crowd_steps_to_the_same_bits_as_the_plain_build(monkeypatch, plain, world):
    fast_states, fast_contacts = crowd_states(world)
    slow_states, slow_contacts = with_library(monkeypatch, plain, lambda: crowd_states(world))
    assert fast_contacts == slow_contacts
    assert fast_states.tobytes() == slow_states.tobytes()


def run_bits(world: World, seed: int):
    r = native.run(FIG5, world, seed, 0, record=True)
    t = r.trajectory
    return (r.food, r.pickups, native.last_contacts,
            b"".join(np.ascontiguousarray(a).tobytes() for a in (t.x, t.y, t.heading, t.motor, t.blackboard)))


def test_a_swarm_run_records_the_same_bits_as_the_plain_build(monkeypatch, plain):
    w = World(physics="kbt", grid_cols=12, grid_rows=12, grid_spacing=0.034, test_length=20.0)
    fast = [run_bits(w, s) for s in (0, 1)]
    slow = with_library(monkeypatch, plain, lambda: [run_bits(w, s) for s in (0, 1)])
    assert fast == slow
    assert all(f[2] > 0.5 * 144 * 200 for f in fast)  # a crowd: most robots touch another at every step


def scattered_states(world: World, steps: int = 200) -> tuple[np.ndarray, list[int]]:
    """Robots scattered over the arena, driven every which way at about 1 cm/s: contacts come and go
    all the time, between pairs the contacts' list found apart (it is rebuilt every few steps)."""
    rng = np.random.default_rng(11)
    xy = rng.uniform(-0.55, 0.55, (500, 2)) * (1.0, 0.38 / 0.55)
    arena = native.Arena(world, [tuple(p) for p in xy], rng.uniform(-math.pi, math.pi, len(xy)))
    goal = np.zeros((len(xy), 3))
    out = []
    for k in range(steps):
        if k % 10 == 0:
            goal[:, 0:2] = rng.normal(0, 0.01, (len(xy), 2))
            goal[:, 2] = rng.normal(0, 2.0, len(xy))
        arena.step(goal)
        out.append((arena.state(), arena.contacts))
    assert sum(c for _, c in out) > 0.3 * len(xy) * steps  # contacts aplenty
    return np.array([s for s, _ in out]), [c for _, c in out]


def test_scattered_robots_on_the_move_step_to_the_same_bits_as_the_plain_build(monkeypatch, plain):
    fast_states, fast_contacts = scattered_states(WORLD)
    slow_states, slow_contacts = with_library(monkeypatch, plain, lambda: scattered_states(WORLD))
    assert fast_contacts == slow_contacts
    assert fast_states.tobytes() == slow_states.tobytes()


def heap_states(world: World, sd: float, steps: int = 60) -> tuple[np.ndarray, list[int]]:
    """Sixty robots dropped close together: more pairs within 3 radii of each other (the contacts'
    list's reach), and for the denser heap more contacts, than the core has room for at first
    (4 n + 16), so the list and the contacts grow, while the heap bursts apart."""
    rng = np.random.default_rng(5)
    xy = rng.normal(0.0, sd, (60, 2))
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert np.triu(d < 3 * world.robot_radius, 1).sum() > 4 * len(xy) + 16
    arena = native.Arena(world, [tuple(p) for p in xy], rng.uniform(-math.pi, math.pi, len(xy)))
    goal = np.zeros((len(xy), 3))
    out = []
    for _ in range(steps):
        arena.step(goal)
        out.append((arena.state(), arena.contacts))
    return np.array([s for s, _ in out]), [c for _, c in out]


@pytest.mark.parametrize("sd", [0.03, 0.05])
def test_a_heap_bursting_apart_steps_to_the_same_bits_as_the_plain_build(monkeypatch, plain, sd):
    fast_states, fast_contacts = heap_states(WORLD, sd)
    slow_states, slow_contacts = with_library(monkeypatch, plain, lambda: heap_states(WORLD, sd))
    assert fast_contacts == slow_contacts
    assert fast_contacts[0] > (4 * 60 + 16 if sd < 0.04 else 0)
    assert fast_states.tobytes() == slow_states.tobytes()


def has_avx2() -> bool:
    """Whether this processor has AVX2, asked of the operating system, not of the core."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        pytest.skip("no /proc/cpuinfo to tell whether the processor has AVX2")
    return any(line.startswith("flags") and "avx2" in line.split() for line in info.splitlines())


def pile_contacts(world: World, side: int, steps: int = 40) -> tuple[list[int], int]:
    """A side x side pile pushed into a corner: each step's contacts, and the contacts solved four at a time."""
    xy = [(0.6 - 0.034 * c, 0.4 - 0.034 * r) for r in range(side) for c in range(side)]
    arena = native.Arena(world, xy, [0.0] * len(xy))
    goal = np.tile([0.05, 0.05, 1.0], (len(xy), 1))
    contacts = []
    for _ in range(steps):
        arena.step(goal)
        contacts.append(arena.contacts)
    return contacts, arena.quad_contacts


def test_crowds_are_solved_four_at_a_time_exactly_where_the_processor_has_avx2():
    # the comparisons above would pass as well if the quads were never taken: here they must be,
    # at every step with QUAD_MIN contacts or more and at no other, on a processor with AVX2
    contacts, quads = pile_contacts(WORLD, 12)
    assert min(contacts) < QUAD_MIN <= max(contacts)  # steps of either kind
    assert quads == (sum(c for c in contacts if c >= QUAD_MIN) if has_avx2() else 0)
    few, quads = pile_contacts(WORLD, 4)  # the paper's scale: never
    assert max(few) > 0 and quads == 0


def test_the_reference_builds_solve_no_contacts_four_at_a_time(monkeypatch, plain, request):
    _, quads = with_library(monkeypatch, plain, lambda: pile_contacts(WORLD, 12))
    expect_quads = request.node.callspec.params["plain"] == "unguided" and has_avx2()
    assert (quads > 0) == expect_quads

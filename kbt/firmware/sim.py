"""`kbt sim --controller firmware`: every robot runs the firmware's host build in kbt's world.

The world is kbt sim's own, on either engine (world parameter `physics`):
kbt's (one `kbt.sim.native.Arena` a run, stepped with goal velocities) or
pymunk's (the same batches of arenas in one space, built by
`kbt.sim.engine.Batch`), with the same start headings, control phases,
motion biases, per-step noise and reception draws for run i under a seed as
the model's run.  Only the controller differs: instead of the model's, one C
call a physics step (kbt_host.c, `kbt_world_step`) runs every
robot's program: its loop at each kilo_tick of the step (kilo_ticks from the
robot's simulated time since its start, 31 a second), with the region under
it for get_ambientlight (through the program's classifier: the host emulates
the projector), then the messages (range, reception probability, distance
rounded to a millimetre for estimate_distance), then every body's drive
toward the goal velocities of its motor duties.  Food is counted by each
robot's program (its pickups and deliveries).

Timing differs from the model's by design only in its grain: the model
samples the region at whole physics steps (8 Hz on a 10 Hz clock), the
firmware at kilo_ticks (every 31/8 ticks), so about one sample in eight is
taken one physics step later; control steps and messages fall on the same
physics steps as the model's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from ..nodes import Node
from ..resources import resources
from . import Config, program_files
from .host import Firmware

TICKS_PER_SEC = 31


def world_params(world, layout: int) -> np.ndarray:
    """kbt_host.c's W_* parameters, in order (layout 0: pymunk's records and forces, 1: kbt's Arena and goals)."""
    from ..sim.engine import robot_moment

    return np.array([
        world.nest_radius**2, world.food_radius**2, world.message_range**2, world.reception_prob, world.dt,
        world.message_steps, world.forward_speed, world.turn_speed, world.turn_forward_speed,
        world.turn_centre_offset, world.linear_noise, world.angular_noise, world.velocity_damping,
        world.velocity_damping * robot_moment(world), world.n_robots, TICKS_PER_SEC / world.physics_rate,
        world.n_steps, layout], dtype=np.float64)


_LIBS: dict = {}


def firmware_for(tree: Node, world, config: Config | None = None) -> Firmware:
    """The host build of the program for `tree` in `world` (one per process and program)."""
    config = Config.from_world(world) if config is None else config
    files = program_files(tree, "kbt sim", config, force=True)
    key = (files["bt_tree.h"], files["kbt_config.h"])
    if key not in _LIBS:
        _LIBS[key] = Firmware(files, config)
    return _LIBS[key]


def run_batch_firmware(tree: Node, world, seed: int, batch: int, config: Config | None = None):
    """Simulate batch `batch` whole with the firmware controller: its runs' results."""
    import pymunk.batch as pb

    from ..sim import _kernels as K
    from ..sim.engine import Batch, RunResult, batch_runs

    runs = list(batch_runs(world, batch))
    sim = Batch(tree, world, int(seed), runs)  # the world: space, bodies, phases, biases, noise, keys
    fw = firmware_for(tree, world, config)
    N = sim.N
    fw.new(N, (int(seed) * 1_000_003 + batch) % 2**64)
    fw.lib.kbt_world_config(world_params(world, 0))
    phase = np.ascontiguousarray(sim.ist[K.I_PHASE], dtype=np.int64)
    cx = np.ascontiguousarray(sim.fst[K.F_CX])
    bias_v = np.ascontiguousarray(sim.fst[K.F_BIAS_V])
    bias_w = np.ascontiguousarray(sim.fst[K.F_BIAS_W])
    noise = np.ascontiguousarray(sim.noise, dtype=np.float32)
    keys = np.ascontiguousarray(sim.keys, dtype=np.uint64)
    drive = sim.drive
    space, gbuf, dbuf = sim.space, sim._gbuf, sim._dbuf
    get, set_ = pb.get_space_bodies, pb.set_space_bodies
    fields_get = pb.BodyFields.ANGLE | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
    fields_set = pb.BodyFields.FORCE | pb.BodyFields.TORQUE
    pos = sim._read_poses()
    fw.lib.kbt_world_boot(pos, cx)
    step_fn = fw.lib.kbt_world_step
    dt = world.dt
    arrays = ((pos, np.float64, N * K.POS_STRIDE), (cx, np.float64, N), (phase, np.int64, N), (bias_v, np.float64, N),
              (bias_w, np.float64, N), (noise, np.float32, noise.size), (keys, np.uint64, N),
              (drive, np.float64, N * K.DRIVE_STRIDE))
    for a, dtype, size in arrays:
        if a.dtype != dtype or not a.flags.c_contiguous or a.size < size:
            raise RuntimeError("kbt firmware: unexpected world array layout")
    addresses = [a.ctypes.data for a, _, _ in arrays]
    for step in range(world.n_steps):
        gbuf.clear()
        get(space, fields_get, gbuf)
        if step % 128 == 0 and sim._read_poses().ctypes.data != addresses[0]:
            raise RuntimeError("pymunk.batch moved its buffer")
        step_fn(step, *addresses)
        set_(space, fields_set, dbuf)
        space.step(dt)
    deliveries, pickups = fw.counts()
    n = world.n_robots
    k = resources(tree).k
    out = []
    for b, run in enumerate(runs):
        food = int(deliveries[b * n:(b + 1) * n].sum())
        picked = int(pickups[b * n:(b + 1) * n].sum())
        out.append(RunResult(run, food, picked, k * food / world.food_max))
    return out


def run_firmware_arena(tree: Node, world, seed: int, run: int, config: Config | None = None):
    """Simulate run `run` with the firmware controller on kbt's engine (`kbt.sim.native.Arena`).

    The run's randomness is drawn from `run_rng(seed, run)` in the order
    kbt.sim.native.run draws it, so the run starts as the model's run does.
    """
    import ctypes
    import math

    from ..sim.engine import RunResult, run_rng, start_positions
    from ..sim.native import Arena

    w = world
    n, ts = w.n_robots, w.tick_steps
    rng = run_rng(int(seed), run)
    heading = rng.uniform(-math.pi, math.pi, n)
    phase = rng.integers(0, ts, n).astype(np.int64)
    bias_v = np.ascontiguousarray(rng.standard_normal(n) * w.linear_bias)
    bias_w = np.ascontiguousarray(rng.standard_normal(n) * w.angular_bias)
    key = int(rng.integers(0, 2**64, dtype=np.uint64, endpoint=False))
    noise = np.empty((w.n_steps, n, 2), dtype=np.float32)
    rng.standard_normal(out=noise, dtype=np.float32)
    xy = np.ascontiguousarray(start_positions(w), dtype=np.float64)
    arena = Arena(w, xy, heading)
    fw = firmware_for(tree, w, config)
    fw.new(n, (int(seed) * 1_000_003 + run) % 2**64)
    fw.lib.kbt_world_config(world_params(w, 1))
    keys = np.full(n, key, dtype=np.uint64)
    cx = np.zeros(n)
    state = np.zeros((n, 6))
    goal = np.zeros((n, 3))
    # kbt's Arena, called without its per-step checks and allocations (`Arena.step`, `Arena.state`)
    lib, handle = arena._lib, arena._h
    dptr = ctypes.POINTER(ctypes.c_double)
    state_p, goal_p = state.ctypes.data_as(dptr), goal.ctypes.data_as(dptr)
    lib.ksim_arena_get(handle, state_p)
    fw.lib.kbt_world_boot(state, cx)
    addresses = [a.ctypes.data for a in (state, cx, phase, bias_v, bias_w, noise, keys, goal)]
    step_fn = fw.lib.kbt_world_step
    for step in range(w.n_steps):
        lib.ksim_arena_get(handle, state_p)
        step_fn(step, *addresses)
        lib.ksim_arena_step(handle, goal_p)
    deliveries, pickups = fw.counts()
    food = int(deliveries.sum())
    return RunResult(run, food, int(pickups.sum()), resources(tree).k * food / w.food_max)


def run_unit_firmware(tree: Node, world, seed: int, unit: Sequence[int], config: Config | None = None) -> list:
    """One unit of work of `kbt.sim.engine.units_of`: a pymunk batch, or one run on kbt's engine."""
    if getattr(world, "physics", "pymunk") == "pymunk":
        return run_batch_firmware(tree, world, seed, unit[0] // world.batch, config)
    return [run_firmware_arena(tree, world, seed, r, config) for r in unit]


def simulate_firmware(tree: Node, world, seed: int, runs: Iterable[int], *, workers: int = 1,
                      config: Config | None = None, record=False,
                      on_batch: Callable[[list], None] | None = None) -> list:
    """Results of `runs` (in that order) with the firmware controller; batches spread over `workers`.

    (`record` is accepted for the signature of kbt.sim.parallel.simulate_many; trajectories are not recorded.)
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from ..sim.engine import _check_runs, units_of

    wanted = _check_runs(runs, seed)
    units = units_of(world, wanted)
    done: dict = {}

    def take(results: Sequence) -> None:
        done.update((r.run, r) for r in results)
        if on_batch is not None:
            on_batch(list(results))

    if workers <= 1 or len(units) <= 1:
        for u in units:
            take(run_unit_firmware(tree, world, seed, u, config))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(units)), mp_context=ctx) as pool:
            futures = [pool.submit(run_unit_firmware, tree, world, seed, u, config) for u in units]
            for f in futures:
                take(f.result())
    return [done[r] for r in wanted]

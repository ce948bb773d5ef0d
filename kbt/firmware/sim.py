"""`kbt sim --controller firmware`: every robot runs the firmware's host build in kbt's world.

The world is kbt sim's own: the same batches of arenas in one pymunk space,
the same start headings, control phases, motion biases, per-step noise and
reception draws for run i under a seed (built by `kbt.sim.engine.Batch`).
Only the controller differs: instead of the model's kernels and vectorised
tree, one C call a physics step (kbt_host.c, `kbt_world_step`) runs every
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


def world_params(world) -> np.ndarray:
    """kbt_host.c's W_* parameters, in order."""
    from ..sim.engine import robot_moment

    return np.array([
        world.nest_radius**2, world.food_radius**2, world.message_range**2, world.reception_prob, world.dt,
        world.message_steps, world.forward_speed, world.turn_speed, world.turn_forward_speed,
        world.turn_centre_offset, world.linear_noise, world.angular_noise, world.velocity_damping,
        world.velocity_damping * robot_moment(world), world.n_robots, TICKS_PER_SEC / world.physics_rate,
        world.n_steps], dtype=np.float64)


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

    if getattr(world, "physics", "pymunk") != "pymunk":  # the firmware's world loop drives pymunk's bodies
        import dataclasses

        world = dataclasses.replace(world, physics="pymunk")
    runs = list(batch_runs(world, batch))
    sim = Batch(tree, world, int(seed), runs)  # the world: space, bodies, phases, biases, noise, keys
    fw = firmware_for(tree, world, config)
    N = sim.N
    fw.new(N, (int(seed) * 1_000_003 + batch) % 2**64)
    fw.lib.kbt_world_config(world_params(world))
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


def simulate_firmware(tree: Node, world, seed: int, runs: Iterable[int], *, workers: int = 1,
                      config: Config | None = None, record=False,
                      on_batch: Callable[[list], None] | None = None) -> list:
    """Results of `runs` (in that order) with the firmware controller; batches spread over `workers`.

    (`record` is accepted for the signature of kbt.sim.parallel.simulate_many; trajectories are not recorded.)
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from ..sim.engine import _check_runs, batches_of

    wanted = _check_runs(runs, seed)
    batches = batches_of(world, wanted)
    done: dict = {}

    def take(results: Sequence) -> None:
        done.update((r.run, r) for r in results)
        if on_batch is not None:
            on_batch(list(results))

    if workers <= 1 or len(batches) <= 1:
        for b in batches:
            take(run_batch_firmware(tree, world, seed, b, config))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(batches)), mp_context=ctx) as pool:
            futures = [pool.submit(run_batch_firmware, tree, world, seed, b, config) for b in batches]
            for f in futures:
                take(f.result())
    return [done[r] for r in wanted]

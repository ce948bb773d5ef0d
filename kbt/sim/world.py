"""The foraging world: every parameter of the model in one frozen dataclass.

Defaults are the paper's values (REFERENCE sections 3 to 5); where the paper
is silent (turn kinematics, contacts, the motors' velocity control) they are
those of the authors' own Box2D simulator, kilobox.  `World.load`
reads a TOML file that overrides any of them; `to_dict`/`from_dict` carry a
world through JSON (checkpoints, cluster workers).  Every way in goes through
one check, so an unknown key or a bad value is always an error that names it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import field, fields

from ..errors import UsageError
from ..fastclass import dataclass
from ..io import read_file

TYPE_CHECKING = False  # (typing and pathlib are 11 ms of a plain `kbt sim`'s start-up: annotations only)
if TYPE_CHECKING:
    from pathlib import Path
    from typing import Any


def _p(default: Any, doc: str, unit: str = "", check: str = "positive") -> Any:
    return field(default=default, metadata={"doc": doc, "unit": unit, "check": check})


def _k(default: Any, doc: str, unit: str, kind: str) -> Any:
    """A parameter that is not a plain number: checked by `_check_kind` (kind 'poses' or 'choice:a,b')."""
    return field(default=default, metadata={"doc": doc, "unit": unit, "check": kind, "kind": kind})


@dataclass(frozen=True)
class World:
    """The kilobot foraging experiment: arena, robots, timing, motion, messages, fitness."""

    # Arena and regions (centred on the arena's middle).
    arena_width: float = _p(3.0, "arena size along x, walled", "m")
    arena_height: float = _p(2.0, "arena size along y, walled", "m")
    nest_radius: float = _p(0.2, "nest: disc of this radius at the centre", "m")
    food_radius: float = _p(0.3, "food: everything beyond this distance from the centre", "m")
    # Robots and their start.
    robot_radius: float = _p(0.016, "kilobot body radius (a disc)", "m")
    grid_cols: int = _p(5, "start grid columns (robots = cols x rows)")
    grid_rows: int = _p(5, "start grid rows")
    grid_spacing: float = _p(0.05, "start grid spacing, grid centred on the nest", "m")
    # Timing.
    test_length: float = _p(300.0, "simulated time of one run", "s")
    physics_rate: float = _p(10.0, "physics updates per second", "Hz")
    control_rate: float = _p(2.0, "tree ticks per second (each robot at a random phase)", "Hz")
    sensing_rate: float = _p(8.0, "region sensor samples per second", "Hz")
    median_window: int = _p(7, "region reading: median over this many samples")
    # Motion: two-wheel kinematics, noise and per-robot bias.
    forward_speed: float = _p(8e-3, "forward speed (both motors on)", "m/s")
    turn_speed: float = _p(0.55, "turning rate of ml/mr (one motor on)", "rad/s")
    turn_forward_speed: float = _p(
        4e-3, "speed along the heading while turning (one wheel stopped: half of forward_speed)", "m/s",
        "nonnegative")
    turn_centre_offset: float = _p(
        0.005, "a robot turns about a point this far behind its centre, so the centre also moves sideways at "
        "offset x angular velocity (kilobox: 5 mm)", "m", "nonnegative")
    linear_noise: float = _p(1e-3, "sigma of Gaussian noise on linear velocity, every physics step", "m/s",
                             "nonnegative")
    angular_noise: float = _p(0.2, "sigma of Gaussian noise on angular velocity, every physics step", "rad/s",
                              "nonnegative")
    linear_bias: float = _p(1.3e-3, "sigma of each robot's fixed linear velocity bias", "m/s", "nonnegative")
    angular_bias: float = _p(0.06, "sigma of each robot's fixed angular velocity bias", "rad/s", "nonnegative")
    # Messages, gradients, smoothing.
    message_rate: float = _p(2.0, "messages each robot sends per second", "Hz")
    message_range: float = _p(0.116, "reception range, centre to centre", "m")
    reception_prob: float = _p(0.95, "chance that a robot in range receives a message", "", "probability")
    hop_limit: int = _p(7, "hop counts saturate here (no gradient)")
    far_distance: float = _p(0.5, "gradient distance when there is no gradient", "m")
    smoothing_window: int = _p(5, "moving average of distances and density over this many ticks")
    # Fitness (equations 1 and 2): food_max = n * fitness_speed * test_length / (2 * fitness_distance).
    fitness_speed: float = _p(8e-3, "v_avg of equation 1", "m/s")
    fitness_distance: float = _p(0.1, "fn_dist of equation 1 (nest edge to food edge)", "m")
    runs: int = _p(10, "simulations per fitness evaluation")
    # Where the authors' simulator kilobox differs (the `kilobox` preset, kbt/sim/presets.py; see
    # benchmarks/KILOBOX.md).  Each default keeps the paper's model above unchanged.
    start_poses: tuple = _k(
        (), "fixed start poses (x, y, heading) relative to the arena centre, one per robot, robot i at "
        "pose i; empty: the start grid with headings uniform in (-pi, pi)", "m, m, rad", "poses")
    kilotick: float = _p(
        0.0, "0: the tree, the region sensor and messages run on the physics clock at control_rate, "
        "sensing_rate and message_rate; > 0: each robot keeps its own kilobot clock ticking at this period "
        "(kilobox: 0.032768), ticks its tree every control_kiloticks and samples every sensing_kiloticks "
        "of it, and sends every 1/message_rate s of its own time", "s", "nonnegative")
    control_kiloticks: int = _p(17, "with kilotick > 0: kilobot ticks between tree ticks (kilobox: 17)")
    sensing_kiloticks: int = _p(5, "with kilotick > 0: kilobot ticks between region samples (kilobox: 5)")
    clock_rate_sd: float = _p(
        0.0, "with kilotick > 0: sigma of each robot's clock rate, 1 + N(0, this) local seconds per "
        "second (kilobox: 0.025)", "", "nonnegative")
    clock_offset: float = _p(
        0.0, "with kilotick > 0: each robot's clock starts uniform in [0, this] s ahead (kilobox: 0.2)", "s",
        "nonnegative")
    region_filter: str = _k(
        "median", "how the region sensor filters its last median_window samples: 'median' (codes ordered "
        "nest < gap < food) or 'majority' (a region only if more than half the samples agree, else the "
        "gap: kilobox)", "", "choice:median,majority")
    initial_density: float = _p(
        0.0, "the density moving average (and the density of the tick before the first) starts full of "
        "this (kilobox: 1000)", "1/m^2", "nonnegative")
    distance_resolution: float = _p(
        0.0, "received distances are truncated to a multiple of this; 0: exact (kilobox: whole mm, 0.001)",
        "m", "nonnegative")
    gradient_ties: str = _k(
        "shortest", "among the offers with the fewest hops since the last tick: the 'shortest' resulting "
        "distance, or the 'first' heard (kilobox)", "", "choice:shortest,first")
    hops_without_messages: str = _k(
        "limit", "a tick that heard no message: hop counts go to hop_limit ('limit'), or keep their last "
        "value while distances go to far_distance ('keep': kilobox)", "", "choice:limit,keep")
    restitution: float = _p(
        0.0, "restitution of contacts (kilobox: 0.1, which Box2D applies only above 0.01 m/s)", "",
        "probability")
    wall_radius: float = _p(
        0.0, "the walls' skin: segments this thick on each side (kilobox: Box2D's chain radius, 0.001)", "m",
        "nonnegative")
    # Physics engine and batching.
    velocity_damping: float = _p(
        5.0, "the motors pull velocity and angular velocity toward their goals by a force m x this x "
        "(goal - v) and a torque I x this x (goal - w) (kilobox: 5; physics_rate, the most, reaches the goal "
        "in one step)", "1/s")
    robot_friction: float = _p(0.8, "friction coefficient of robot-robot contacts (kilobox: 0.8)", "",
                               "nonnegative")
    wall_friction: float = _p(
        0.4, "friction coefficient of robot-wall contacts (Box2D mixes kilobox's 0.8 with its default 0.2 "
        "for walls: sqrt(0.8 x 0.2))", "", "nonnegative")
    collision_slop: float = _p(5e-4, "overlap pymunk allows before pushing bodies apart", "m", "nonnegative")
    solver_iterations: int = _p(10, "pymunk solver iterations per step")
    batch: int = _p(10, "pymunk engine: arenas per physics space (run i always runs in batch i // batch, slot "
                    "i % batch)")
    physics: str = _p("kbt", "physics engine: \"kbt\" (kbt's own, in C: one arena per run) or \"pymunk\" "
                      "(the reference: batches of arenas in one pymunk space)", "", "choice:kbt,pymunk")

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _check_any(f, getattr(self, f.name), ""))
        _check_relations(self, "")
        _check_kilobox_relations(self, "")

    # ------------------------------------------------------------------
    # Derived quantities, in one place.

    @property
    def n_robots(self) -> int:
        return self.grid_cols * self.grid_rows

    @property
    def n_steps(self) -> int:
        return round(self.test_length * self.physics_rate)

    @property
    def dt(self) -> float:
        return 1.0 / self.physics_rate

    @property
    def tick_steps(self) -> int:
        """Physics steps per control period."""
        return round(self.physics_rate / self.control_rate)

    @property
    def message_steps(self) -> int:
        return round(self.physics_rate / self.message_rate)

    @property
    def food_max(self) -> float:
        """Equation 1: 300 for the paper's setup."""
        return self.n_robots * self.fitness_speed * self.test_length / (2.0 * self.fitness_distance)

    # ------------------------------------------------------------------
    # In and out.

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "world") -> World:
        """A world from a mapping of overrides; unknown keys and bad values raise `UsageError`."""
        if not isinstance(data, dict):
            raise UsageError(f"{source}: a world is a table of parameters, not {type(data).__name__}")
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                close = _close_matches(str(key), known, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise UsageError(f"{source}: unknown world parameter '{key}'{hint}")
            values[key] = _check_any(known[key], value, f"{source}: ")
        try:
            return cls(**values)
        except UsageError as err:
            raise UsageError(f"{source}: {err}") from None

    @classmethod
    def load(cls, path: str | Path) -> World:
        """A world from a TOML file of overrides (flat keys, or grouped in tables).

        A top-level `preset = "NAME"` key starts from that preset (kbt/sim/presets.py);
        the file's other keys override it.
        """
        return cls.from_dict(_file_overrides(path), str(path))

    @classmethod
    def preset(cls, name: str) -> World:
        """The built-in world `name` (`kbt.sim.presets.PRESETS`)."""
        return cls.from_dict(_preset_overrides(name, "world"), f"preset '{name}'")

    @classmethod
    def resolve(cls, specs: Sequence[str | Path]) -> World:
        """`--world SPEC ...`: preset names and TOML files, each overriding those before it.

        No specs: the paper's world.  A spec that names a preset is that preset
        (write ./NAME for a file called NAME).  Errors name the spec that caused them.
        """
        merged: dict[str, Any] = {}
        world = cls()
        for spec in specs:
            merged.update(_spec_overrides(spec))
            world = cls.from_dict(merged, str(spec))
        return world

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str]]:
        """(name, default, unit, doc) for every parameter, in declaration order."""
        return [(f.name, f.default, f.metadata["unit"], f.metadata["doc"]) for f in fields(cls)]


# The largest value of each parameter the simulator is meant for (the smallest is the field's `check`:
# positive, non-negative, a probability; integers at least 1).  Far beyond any kilobot experiment, they keep
# every quantity finite and every count inside the kernels' integers; time and memory are bounded
# separately (`_check_relations`, `memory_estimate`).
MAXIMA: dict[str, float] = {
    "arena_width": 1000.0, "arena_height": 1000.0, "nest_radius": 500.0, "food_radius": 1000.0,
    "robot_radius": 1.0, "grid_cols": 4096, "grid_rows": 4096, "grid_spacing": 100.0,
    "test_length": 86400.0, "physics_rate": 1000.0, "control_rate": 1000.0, "sensing_rate": 1000.0,
    "median_window": 1001, "forward_speed": 10.0, "turn_speed": 100.0, "turn_forward_speed": 10.0,
    "turn_centre_offset": 1.0, "linear_noise": 10.0, "angular_noise": 100.0, "linear_bias": 10.0,
    "angular_bias": 100.0, "message_rate": 1000.0, "message_range": 1000.0, "reception_prob": 1.0, "hop_limit": 255,
    "far_distance": 1000.0, "smoothing_window": 1000, "fitness_speed": 10.0, "fitness_distance": 1000.0,
    "runs": 100_000, "velocity_damping": 1000.0, "robot_friction": 100.0, "wall_friction": 100.0,
    "collision_slop": 1.0, "solver_iterations": 1000, "batch": 1000,
}
# kilobox's parameters (the `kilobox` preset).
MAXIMA.update({
    "kilotick": 1.0, "control_kiloticks": 100_000, "sensing_kiloticks": 100_000, "clock_rate_sd": 0.2,
    "clock_offset": 3600.0, "initial_density": 1e7, "distance_resolution": 1.0, "restitution": 1.0,
    "wall_radius": 1.0,
})
# The smallest positive value where a tiny one breaks a quantity (food_max divides by fitness_distance).
MINIMA: dict[str, float] = {"fitness_distance": 1e-6, "robot_radius": 1e-4}
# Above this many physics steps in one run (a day at 1000 Hz), a run would take days to simulate.
MAX_STEPS = 10_000_000
# A control or message period of at most this many physics steps (the engine keeps a group per phase).
MAX_PERIOD_STEPS = 10_000


def _close_matches(word: str, possibilities, n: int) -> list[str]:
    """difflib.get_close_matches, imported only for an error message (difflib: 2 ms of start-up)."""
    import difflib

    return difflib.get_close_matches(word, possibilities, n=n)


def _int_text(value: int) -> str:
    """`value` for a message; whole numbers too long for str() (over 4300 digits) are summarised."""
    return str(value) if abs(value) < 10**30 else f"a {len(format(abs(value), 'x')) * 4}-bit number"


def _check(f: dataclasses.Field, value: Any, where: str) -> Any:
    """The value for field `f`, or a `UsageError` naming the field."""
    name = f.name
    check = f.metadata["check"]
    if check.startswith("choice:"):
        choices = check[len("choice:"):].split(",")
        if value not in choices:
            listed = ", ".join(f'"{c}"' for c in choices)
            raise UsageError(f"{where}world parameter '{name}' must be one of {listed}, got {value!r}")
        return value
    most = MAXIMA.get(name)
    if f.type in ("int", int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise UsageError(f"{where}world parameter '{name}' must be an integer, got {value!r}")
        if value < 1:
            raise UsageError(f"{where}world parameter '{name}' must be at least 1, got {_int_text(value)}")
        if most is not None and value > most:
            raise UsageError(f"{where}world parameter '{name}' must be at most {most:g}, got {_int_text(value)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f"{where}world parameter '{name}' must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # a whole number beyond any float
        raise UsageError(f"{where}world parameter '{name}' must be at most {most or 0:g}, "
                         f"got {_int_text(value)}") from None
    if not math.isfinite(value):
        raise UsageError(f"{where}world parameter '{name}' must be finite, got {value}")
    if check == "positive" and not value > 0:
        raise UsageError(f"{where}world parameter '{name}' must be positive, got {value:g}")
    if check == "nonnegative" and not value >= 0:
        raise UsageError(f"{where}world parameter '{name}' must not be negative, got {value:g}")
    if check == "probability" and not 0.0 <= value <= 1.0:
        raise UsageError(f"{where}world parameter '{name}' must be in [0, 1], got {value:g}")
    least = MINIMA.get(name)
    if least is not None and value < least:
        raise UsageError(f"{where}world parameter '{name}' must be at least {least:g}, got {value:g}")
    if most is not None and value > most:
        raise UsageError(f"{where}world parameter '{name}' must be at most {most:g}, got {value:g}")
    return value


def _whole(w: World, a: str, b: str, where: str) -> None:
    ratio = getattr(w, a) / getattr(w, b)
    if ratio < 0.999 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise UsageError(
            f"{where}world parameter '{b}' must divide '{a}' into a whole number of steps "
            f"(got {getattr(w, a):g} / {getattr(w, b):g})")


def _check_relations(w: World, where: str) -> None:
    """Constraints between parameters (each names the parameter to change)."""
    for rate in ("control_rate", "message_rate", "sensing_rate"):
        if getattr(w, rate) > w.physics_rate * (1 + 1e-12):
            raise UsageError(f"{where}world parameter '{rate}' must be at most physics_rate "
                             f"({w.physics_rate:g}): one event per physics step at most, got {getattr(w, rate):g}")
        if getattr(w, rate) * w.test_length < 1 - 1e-9:
            raise UsageError(f"{where}world parameter '{rate}' must be at least 1 / test_length "
                             f"({1 / w.test_length:g} Hz): at least one event per run, got {getattr(w, rate):g}")
    _whole(w, "physics_rate", "control_rate", where)
    _whole(w, "physics_rate", "message_rate", where)
    for rate in ("control_rate", "message_rate"):
        if w.physics_rate / getattr(w, rate) > MAX_PERIOD_STEPS + 1e-6:
            raise UsageError(f"{where}world parameter '{rate}' must be at least physics_rate / {MAX_PERIOD_STEPS} "
                             f"({w.physics_rate / MAX_PERIOD_STEPS:g} Hz): the simulator keeps one group of "
                             f"robots per phase, got {getattr(w, rate):g}")
    if w.n_steps > MAX_STEPS:
        raise UsageError(f"{where}world parameter 'test_length' x 'physics_rate' must be at most {MAX_STEPS} "
                         f"physics steps per run, got {w.n_steps}")
    # The geometry the model relies on: the nest, the food region and the start grid inside the arena.
    if w.nest_radius >= min(w.arena_width, w.arena_height) / 2:
        raise UsageError(f"{where}world parameter 'nest_radius' must be less than half the arena's smaller side "
                         f"({min(w.arena_width, w.arena_height) / 2:g}) so the nest is inside it, got {w.nest_radius:g}")
    if w.food_radius < w.nest_radius:
        raise UsageError(f"{where}world parameter 'food_radius' must be at least nest_radius "
                         f"({w.nest_radius:g}), got {w.food_radius:g}")
    reach = math.hypot(w.arena_width / 2 - w.robot_radius, w.arena_height / 2 - w.robot_radius)
    if w.food_radius >= reach:
        raise UsageError(f"{where}world parameter 'food_radius' must be less than {reach:g} (the farthest a robot's "
                         f"centre gets from the nest) so the food region is inside the arena, got {w.food_radius:g}")
    if w.grid_spacing < 2 * w.robot_radius:
        raise UsageError(f"{where}world parameter 'grid_spacing' must be at least the robot diameter "
                         f"({2 * w.robot_radius:g}) so robots start apart, got {w.grid_spacing:g}")
    half_w = (w.grid_cols - 1) * w.grid_spacing / 2 + w.robot_radius
    half_h = (w.grid_rows - 1) * w.grid_spacing / 2 + w.robot_radius
    if half_w >= w.arena_width / 2 or half_h >= w.arena_height / 2:
        raise UsageError(f"{where}world parameter 'arena_width'/'arena_height': the start grid does not "
                         "fit in the arena")
    if w.n_robots > 4096:
        raise UsageError(f"{where}world parameter 'grid_cols' x 'grid_rows' must be at most 4096 robots, "
                         f"got {w.n_robots}")
    if w.velocity_damping > w.physics_rate * (1 + 1e-12):
        raise UsageError(f"{where}world parameter 'velocity_damping' must be at most physics_rate "
                         f"({w.physics_rate:g}): more overshoots the goal every step, got {w.velocity_damping:g}")
    if w.wall_friction > 0 and w.robot_friction == 0:
        raise UsageError(f"{where}world parameter 'wall_friction' needs robot_friction > 0 (pymunk multiplies "
                         "the two shapes' coefficients)")
    if w.n_steps < 1:
        raise UsageError(f"{where}world parameter 'test_length' must be at least one physics step")
    if not (math.isfinite(w.food_max) and w.food_max > 0):
        raise UsageError(f"{where}world parameter 'fitness_distance': food_max (equation 1) must be a finite "
                         f"positive number, got {w.food_max}")
    need = memory_estimate(w)
    limit = memory_limit()
    if need > limit:
        unit = f"one batch of {w.batch} runs" if getattr(w, "physics", "pymunk") == "pymunk" else "one run"
        raise UsageError(f"{where}world: {unit} needs about {_gib(need)} of memory, more than the {_gib(limit)} "
                         "available; lower 'batch', 'test_length' or the robot count")


# ----------------------------------------------------------------------
# Memory: estimated from the shapes the simulator allocates, checked before allocating.

def memory_estimate(w: World, runs: int | None = None, record: bool = False) -> int:
    """Bytes one unit of work of `w` needs while it simulates (a batch of `w.batch` runs for pymunk,
    one run for kbt's engine), plus (for `runs` runs kept by the caller) their results and, with
    `record`, their trajectories.  An estimate from the array shapes the engines allocate
    (kbt.sim.engine, kbt.sim.native), so that a simulation that cannot fit is refused before it starts."""
    n = w.n_robots
    pymunk = getattr(w, "physics", "pymunk") == "pymunk"
    B = w.batch if pymunk else 1
    N = n * B
    n_ticks = -(-w.n_steps // w.tick_steps)
    # per robot and control step: pose, motor, carrying, blackboard and (up to 16) probm draws
    per_tick = 34 + 40 + 64
    per_unit = (
        B * w.n_steps * n * 2 * 4  # per-step motion noise, float32
        + N * (n + 16) * 8  # inboxes
        + N * (w.median_window + 32 * w.smoothing_window + 40 * 8)  # filters and per-robot state
        + (w.tick_steps + w.message_steps) * 100  # the phase groups
        + (N * 2000 if pymunk else 64 << 20)  # pymunk's bodies and shapes; the C core's grids (at most 4M cells)
        + (n_ticks * N * per_tick if record else 0)  # the unit's trajectories
    )
    kept = 0
    if runs is not None:
        kept = runs * (300 + (n_ticks * n * (per_tick + 60) if record else 0))  # results; the record's columns
    return per_unit + kept


def memory_limit() -> int:
    """The memory one kbt process may use: physical memory, or less under `ulimit -v`."""
    limit = 1 << 62
    try:
        limit = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        pass
    soft = address_space_limit()
    if soft is not None and soft > 0:
        limit = min(limit, soft - (300 << 20))  # what Python, numpy and pymunk take before the first batch
    return max(limit, 1 << 26)


def address_space_limit() -> int | None:
    """getrlimit(RLIMIT_AS)'s soft limit (`ulimit -v`), None for none.  Linux's /proc/self/limits shows
    it (the kernel writes "unlimited" for RLIM_INFINITY): read there, importing `resource` (0.4 ms of a
    start) is left to other systems, or to a file that does not say."""
    try:
        with open("/proc/self/limits", "rb") as f:
            text = f.read()
    except OSError:
        text = b""
    for line in text.splitlines():
        if line.startswith(b"Max address space "):
            soft = line[len(b"Max address space "):].split()[:1]
            if soft == [b"unlimited"]:
                return None
            if soft and soft[0].isdigit():
                return int(soft[0])
            break
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return None if soft == resource.RLIM_INFINITY else soft


def _gib(n: int) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def check_memory(w: World, runs: int, workers: int = 1, record: bool = False, what: str = "--runs") -> None:
    """Refuse (UsageError, with the figure) a simulation of `runs` runs on `workers` processes that
    would not fit in memory."""
    need = memory_estimate(w, runs, record) + (max(workers, 1) - 1) * memory_estimate(w)
    limit = memory_limit()
    if need > limit:
        raise UsageError(f"{what} {runs}: the simulation needs about {_gib(need)} of memory, more than the "
                         f"{_gib(limit)} available")


# ----------------------------------------------------------------------
# Presets and the parameters that are not plain numbers (kilobox's).


def _preset_overrides(name: Any, where: str) -> dict[str, Any]:
    from .presets import PRESETS

    if not isinstance(name, str) or name not in PRESETS:
        close = _close_matches(str(name), PRESETS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise UsageError(f"{where}: unknown world preset {name!r}{hint}; presets: {', '.join(PRESETS)}")
    return dict(PRESETS[name].overrides)


def _file_overrides(path: str | Path) -> dict[str, Any]:
    """A TOML world file's overrides, flattened, with its `preset` (if any) applied underneath."""
    import tomllib  # here: only worlds from files need it

    source = str(path)
    text = read_file(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise UsageError(f"{source}: not valid TOML: {err}") from None
    except ValueError as err:  # a whole number over Python's 4300-digit limit
        raise UsageError(f"{source}: a number is out of range: {str(err).split(':')[0]}") from None
    base: dict[str, Any] = {}
    if "preset" in data:
        base = _preset_overrides(data.pop("preset"), f"{source}: key 'preset'")
    flat: dict[str, Any] = {}
    for key, value in data.items():
        # Tables only group keys for the reader ([motion], [messages], ...).
        items = value.items() if isinstance(value, dict) else [(key, value)]
        for k, v in items:
            if k in flat:
                raise UsageError(f"{source}: world parameter '{k}' given twice")
            flat[k] = v
    return {**base, **flat}


def _path_exists(spec: str | Path) -> bool:
    """Path(spec).exists(), for a spec that does not exist as written: pathlib's reading ("x/" is x, a
    stat refused for another reason than a missing file is raised), imported only then."""
    from pathlib import Path

    return Path(spec).exists()


def _spec_overrides(spec: str | Path) -> dict[str, Any]:
    from .presets import PRESETS

    if isinstance(spec, str) and spec in PRESETS:
        return dict(PRESETS[spec].overrides)
    if not os.path.exists(spec) and not _path_exists(spec):
        close = _close_matches(str(spec), PRESETS, n=1)
        hint = f" (did you mean the preset '{close[0]}'?)" if close else ""
        raise UsageError(f"{spec}: no such file, nor a world preset{hint} (presets: {', '.join(PRESETS)})")
    return _file_overrides(spec)


def _check_any(f: dataclasses.Field, value: Any, where: str) -> Any:
    kind = f.metadata.get("kind")
    return _check(f, value, where) if kind is None else _check_kind(f, kind, value, where)


def _check_kind(f: dataclasses.Field, kind: str, value: Any, where: str) -> Any:
    name = f.name
    if kind.startswith("choice:"):
        choices = kind.split(":", 1)[1].split(",")
        if value not in choices:
            raise UsageError(f"{where}world parameter '{name}' must be one of "
                             f"{', '.join(repr(c) for c in choices)}, got {value!r}")
        return value
    if kind == "poses":
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise UsageError(f"{where}world parameter '{name}' must be a list of [x, y, heading], "
                             f"got {value!r}")
        out = []
        for i, pose in enumerate(value):
            ok = isinstance(pose, (list, tuple)) and len(pose) == 3 and all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in pose)
            if not ok:
                raise UsageError(f"{where}world parameter '{name}': pose {i} must be [x, y, heading] "
                                 f"(finite numbers), got {pose!r}")
            out.append(tuple(float(v) for v in pose))
        return tuple(out)
    raise AssertionError(f"unknown parameter kind {kind}")


def _check_kilobox_relations(w: World, where: str) -> None:
    """Constraints between the parameters above (each names the parameter to change)."""
    poses = w.start_poses
    if poses:
        if len(poses) != w.n_robots:
            raise UsageError(f"{where}world parameter 'start_poses' must give one pose per robot "
                             f"(grid_cols x grid_rows = {w.n_robots}), got {len(poses)}")
        hw = w.arena_width / 2 - w.robot_radius - w.wall_radius
        hh = w.arena_height / 2 - w.robot_radius - w.wall_radius
        for i, (x, y, _a) in enumerate(poses):
            if not (abs(x) < hw and abs(y) < hh):
                raise UsageError(f"{where}world parameter 'start_poses': pose {i} ({x:g}, {y:g}) puts the "
                                 "robot through a wall")
        for i in range(len(poses)):
            for j in range(i):
                if math.dist(poses[i][:2], poses[j][:2]) < 2 * w.robot_radius:
                    raise UsageError(f"{where}world parameter 'start_poses': poses {j} and {i} overlap "
                                     f"(centres less than the robot diameter {2 * w.robot_radius:g} apart)")
    half_w = (w.grid_cols - 1) * w.grid_spacing / 2 + w.robot_radius + w.wall_radius
    half_h = (w.grid_rows - 1) * w.grid_spacing / 2 + w.robot_radius + w.wall_radius
    if not poses and (half_w >= w.arena_width / 2 or half_h >= w.arena_height / 2):
        raise UsageError(f"{where}world parameter 'wall_radius': the start grid does not fit inside walls "
                         f"{w.wall_radius:g} m thick")
    if w.kilotick > 0:
        # Each event period must span at least one physics step, or events would be lost.
        for key in ("control_kiloticks", "sensing_kiloticks"):
            if getattr(w, key) * w.kilotick < w.dt:
                raise UsageError(f"{where}world parameter '{key}': {key} x kilotick must be at least one "
                                 f"physics step ({w.dt:g} s)")
        if 1.0 / w.message_rate < w.dt:
            raise UsageError(f"{where}world parameter 'message_rate' must be at most physics_rate with "
                             "kilotick > 0")
        if w.clock_rate_sd > 0.2:
            raise UsageError(f"{where}world parameter 'clock_rate_sd' must be at most 0.2 (a clock that "
                             f"may run backwards), got {w.clock_rate_sd:g}")


# ----------------------------------------------------------------------
# What each engine models (kbt.sim.presets re-exports these: a plain `kbt sim` asks without loading presets).

# World parameters an engine does not model (benchmarks/KILOBOX.md gives the
# specification); a world that sets one of them away from its default runs on
# that engine as if it had not.  kbt's engine (physics = "kbt") models all of
# kilobox's; the pymunk reference none of them.
KILOBOX_PARAMETERS: tuple[str, ...] = (
    "start_poses", "kilotick", "control_kiloticks", "sensing_kiloticks", "clock_rate_sd", "clock_offset",
    "region_filter", "initial_density", "distance_resolution", "gradient_ties", "hops_without_messages",
    "restitution", "wall_radius",
)
NOT_SIMULATED: dict[str, tuple[str, ...]] = {"kbt": (), "pymunk": KILOBOX_PARAMETERS}
# The firmware controller (kbt.firmware.sim) runs on kbt's physics (kbt.sim.native.Arena),
# which has the walls and restitution, but keeps its own start, clocks, sensing and messages.
FIRMWARE_SIMULATES: tuple[str, ...] = ("restitution", "wall_radius")


def not_simulated(world, controller: str = "model") -> list[str]:
    """The parameters of `world` that differ from their defaults but that its engine ignores.

    control_kiloticks, sensing_kiloticks, clock_rate_sd and clock_offset only
    act with kilotick > 0, so they count only then.
    """
    clock_only = {"control_kiloticks", "sensing_kiloticks", "clock_rate_sd", "clock_offset"}
    ignored = NOT_SIMULATED.get(world.physics, KILOBOX_PARAMETERS)
    if controller == "firmware":
        kept = FIRMWARE_SIMULATES if world.physics == "kbt" else ()
        ignored = tuple(p for p in KILOBOX_PARAMETERS if p not in kept)
    out = []
    for f in fields(world):
        if f.name not in ignored or getattr(world, f.name) == f.default:
            continue
        if f.name in clock_only and world.kilotick == 0:
            continue
        out.append(f.name)
    return out

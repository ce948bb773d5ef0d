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
import difflib
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..io import read_file


def _p(default: Any, doc: str, unit: str = "", check: str = "positive") -> Any:
    return field(default=default, metadata={"doc": doc, "unit": unit, "check": check})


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
            object.__setattr__(self, f.name, _check(f, getattr(self, f.name), ""))
        _check_relations(self, "")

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
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise UsageError(f"{source}: unknown world parameter '{key}'{hint}")
            values[key] = _check(known[key], value, f"{source}: ")
        try:
            return cls(**values)
        except UsageError as err:
            raise UsageError(f"{source}: {err}") from None

    @classmethod
    def load(cls, path: str | Path) -> World:
        """A world from a TOML file of overrides (flat keys, or grouped in tables)."""
        import tomllib  # here: only worlds from files need it

        source = str(path)
        text = read_file(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise UsageError(f"{source}: not valid TOML: {err}") from None
        flat: dict[str, Any] = {}
        for key, value in data.items():
            # Tables only group keys for the reader ([motion], [messages], ...).
            items = value.items() if isinstance(value, dict) else [(key, value)]
            for k, v in items:
                if k in flat:
                    raise UsageError(f"{source}: world parameter '{k}' given twice")
                flat[k] = v
        return cls.from_dict(flat, source)

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str]]:
        """(name, default, unit, doc) for every parameter, in declaration order."""
        return [(f.name, f.default, f.metadata["unit"], f.metadata["doc"]) for f in fields(cls)]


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
    if f.type in ("int", int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise UsageError(f"{where}world parameter '{name}' must be an integer, got {value!r}")
        if value < 1:
            raise UsageError(f"{where}world parameter '{name}' must be at least 1, got {value}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f"{where}world parameter '{name}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise UsageError(f"{where}world parameter '{name}' must be finite, got {value}")
    if check == "positive" and not value > 0:
        raise UsageError(f"{where}world parameter '{name}' must be positive, got {value:g}")
    if check == "nonnegative" and not value >= 0:
        raise UsageError(f"{where}world parameter '{name}' must not be negative, got {value:g}")
    if check == "probability" and not 0.0 <= value <= 1.0:
        raise UsageError(f"{where}world parameter '{name}' must be in [0, 1], got {value:g}")
    return value


def _whole(w: World, a: str, b: str, where: str) -> None:
    ratio = getattr(w, a) / getattr(w, b)
    if ratio < 0.999 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise UsageError(
            f"{where}world parameter '{b}' must divide '{a}' into a whole number of steps "
            f"(got {getattr(w, a):g} / {getattr(w, b):g})")


def _check_relations(w: World, where: str) -> None:
    """Constraints between parameters (each names the parameter to change)."""
    _whole(w, "physics_rate", "control_rate", where)
    _whole(w, "physics_rate", "message_rate", where)
    if w.food_radius < w.nest_radius:
        raise UsageError(f"{where}world parameter 'food_radius' must be at least nest_radius "
                         f"({w.nest_radius:g}), got {w.food_radius:g}")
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

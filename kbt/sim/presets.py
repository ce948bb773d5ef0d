"""Built-in worlds: named sets of overrides of the paper's world (`World.preset`, `--world NAME`).

`kilobox` is the authors' own Box2D simulator (github.com/inmo-jang/kilobox,
branch bh_tree) as its world file worlds/evo_forage.world sets it up; every
value's source line is in benchmarks/KILOBOX.md.  A TOML world file starts
from a preset with a top-level `preset = "kilobox"` key, or on the command
line `--world kilobox --world over.toml` (later ones override earlier ones).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from ..fastclass import dataclass


@dataclass(frozen=True)
class Preset:
    """A built-in world: what it is, and its overrides of the paper's world."""

    doc: str
    overrides: dict[str, Any]


# kilobox's motors: a speed constant of 0.000113 m/s per motor unit (world file `params`),
# both motors at 70 (kilolib.h), 15 mm between the wheels (params).
_K, _MOTOR, _WHEELS = 0.000113, 70, 0.015

# worlds/evo_forage.world: 25 robots on the 5 x 5 grid of spacing 0.05 m centred on the
# nest, row by row from (-0.1, -0.1), with these headings in degrees.
_HEADINGS_DEG = (
    -131.628872, 125.076145, 94.958863, -88.175151, -1.643369,
    -18.183217, 54.573470, 103.940406, -146.210549, -169.794908,
    120.875437, -24.203856, 94.420830, -179.241821, -19.660610,
    79.754412, -97.645600, 160.297450, 144.513885, -168.987606,
    -170.839490, 14.908490, 158.093699, -42.766474, -102.024217,
)
_POSES = tuple((round(-0.1 + 0.05 * (i % 5), 12), round(-0.1 + 0.05 * (i // 5), 12), math.radians(a))
               for i, a in enumerate(_HEADINGS_DEG))

PRESETS: dict[str, Preset] = {
    "kilobox": Preset(
        "the authors' simulator kilobox (bh_tree, worlds/evo_forage.world): fixed start poses, its "
        "calibrated motion, per-robot clocks, majority-filtered 5 Hz sensing, its message handling",
        {
            "start_poses": _POSES,
            "forward_speed": _K * _MOTOR,
            "turn_speed": _K * _MOTOR / _WHEELS,
            "turn_forward_speed": _K * _MOTOR / 2,
            "turn_centre_offset": 0.005,
            "linear_noise": 0.0005,
            "angular_noise": 0.3,
            "linear_bias": 0.00125,
            "angular_bias": 0.06,
            # On the physics clock the tree ticks every 6 steps, as kilobox's does for
            # 97% of robots; with kilotick > 0 these three rates give way to the clocks.
            "control_rate": 1 / 0.6,
            "sensing_rate": 5.0,
            "message_rate": 2.0,
            "kilotick": 0.032768,
            "control_kiloticks": 17,
            "sensing_kiloticks": 5,
            "clock_rate_sd": 0.025,
            "clock_offset": 0.2,
            "median_window": 8,
            "region_filter": "majority",
            "initial_density": 1000.0,
            "distance_resolution": 0.001,
            "gradient_ties": "first",
            "hops_without_messages": "keep",
            "restitution": 0.1,
            "wall_radius": 0.001,
        },
    ),
}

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


def describe_presets() -> str:
    """One line per preset, for --help."""
    return "; ".join(f"{name}: {p.doc}" for name, p in PRESETS.items())

"""Built-in worlds: named sets of overrides of the paper's world (`World.preset`, `--world NAME`).

`kilobox` is the authors' own Box2D simulator (github.com/inmo-jang/kilobox,
branch bh_tree) as its world file worlds/evo_forage.world sets it up; every
value's source line is in benchmarks/KILOBOX.md.  A TOML world file starts
from a preset with a top-level `preset = "kilobox"` key, or on the command
line `--world kilobox --world over.toml` (later ones override earlier ones).
"""

from __future__ import annotations

import math
from typing import Any

from ..fastclass import dataclass

# (the parameters each engine models, in kbt.sim.world: a plain `kbt sim` asks without loading the presets)
from .world import FIRMWARE_SIMULATES, KILOBOX_PARAMETERS, NOT_SIMULATED, not_simulated  # noqa: F401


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

def describe_presets() -> str:
    """One line per preset, for --help."""
    return "; ".join(f"{name}: {p.doc}" for name, p in PRESETS.items())

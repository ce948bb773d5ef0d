"""Which world parameters each engine models (`kbt.sim.presets` re-exports these names).

Apart from the presets, so that a plain `kbt sim` can say which of its world's parameters are
ignored without creating the presets (their dataclass and worlds) at start-up.
"""

from __future__ import annotations

from dataclasses import fields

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

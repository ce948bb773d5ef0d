"""The paper's Fig 4: every robot's path over one run, coloured by whether it carried food."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import UsageError
from .engine import RunResult
from .world import World

FORMATS = {".png": "png", ".svg": "svg"}
SEARCHING, CARRYING = "#3b6fb6", "#e0662a"


def trails_format(path: str | Path) -> str:
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise UsageError(f"{path}: trails are drawn as .png or .svg, not '{Path(path).suffix or 'no suffix'}'")
    return fmt


def draw_trails(result: RunResult, world: World, fmt: str = "png", title: str | None = None) -> bytes:
    """The figure as PNG or SVG bytes; `result` must come from a recorded run."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    traj = result.trajectory
    if traj is None:
        raise ValueError("draw_trails needs a run simulated with record=True")
    hw, hh = world.arena_width / 2, world.arena_height / 2
    fig = Figure(figsize=(9, 6.4), dpi=110)
    ax = fig.add_subplot()
    ax.add_patch(Rectangle((-hw, -hh), world.arena_width, world.arena_height,
                           facecolor="#f3ecc8", edgecolor="black", linewidth=1.5, zorder=0))
    ax.add_patch(Circle((0, 0), world.food_radius, facecolor="white", edgecolor="#b8ad7a", zorder=0.1))
    ax.add_patch(Circle((0, 0), world.nest_radius, facecolor="#cfe3f3", edgecolor="#7aa7c7", zorder=0.2))
    segments, colours = [], []
    for r in range(traj.x.shape[1]):
        pts = np.column_stack([traj.x[:, r], traj.y[:, r]])
        segments.extend(np.stack([pts[:-1], pts[1:]], axis=1))
        colours.extend(np.where(traj.carrying[1:, r] != 0, CARRYING, SEARCHING))
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=0.9, zorder=1))
    # Region edges again above the paths, which would hide them.
    for radius, label in ((world.nest_radius, "nest"), (world.food_radius, "food beyond")):
        ax.add_patch(Circle((0, 0), radius, fill=False, edgecolor="black", linestyle="--", linewidth=0.8,
                            zorder=3))
        ax.annotate(label, (radius * 0.7071, -radius * 0.7071), xytext=(4, -4), textcoords="offset points",
                    fontsize="x-small", zorder=3)
    start = traj.x[0], traj.y[0]
    end = traj.x[-1], traj.y[-1]
    ax.scatter(*start, s=10, color="black", zorder=2, label="start")
    ax.scatter(*end, s=14, facecolors="none", edgecolors="black", linewidths=0.8, zorder=2, label="end")
    ax.plot([], [], color=SEARCHING, label="searching")
    ax.plot([], [], color=CARRYING, label="carrying food")
    ax.set_xlim(-hw - 0.05, hw + 0.05)
    ax.set_ylim(-hh - 0.05, hh + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"run {result.run}: {result.food} items collected, fitness {result.fitness:.4f}")
    ax.legend(loc="upper right", fontsize="small", framealpha=0.9)
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format=fmt, metadata={"Software": "kbt"} if fmt == "png" else {"Date": None})
    return out.getvalue()

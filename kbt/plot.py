"""Fig 3 of the paper from `kbt evolve` run directories.

Left: the maximum individual fitness of each lineage per generation, the
maximum across lineages as a line and their distribution as a box plot every
few generations.  Right: the distribution of the fittest individual's
fitness over the final re-evaluation's simulations, one box per run that has
one.  Matplotlib's object API (no pyplot): no GUI backend, no global state.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

from .errors import UsageError
from .io import check_writable, read_file, write_atomic

FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class RunData:
    name: str
    lineages: dict[int, list[float]]  # lineage -> max fitness by generation
    final: list[float] | None  # per-simulation fitness of the final re-evaluation


def load_run(run_dir: str | Path) -> RunData:
    d = Path(run_dir)
    path = d / "history.csv"
    text = read_file(path, missing=f"{d}: no history.csv here (not a kbt evolve run directory)")
    lineages: dict[int, dict[int, float]] = {}
    for n, row in enumerate(csv.DictReader(io.StringIO(text)), start=2):
        try:
            value = float(row["max"])
            lineages.setdefault(int(row["lineage"]), {})[int(row["generation"])] = value
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"{path}:{n}: expected lineage, generation and max columns") from None
        if not math.isfinite(value):
            raise UsageError(f"{path}:{n}: max must be a finite number, got {row['max']}")
    if not lineages:
        raise UsageError(f"{path}: no generations yet")
    curves = {}
    for li, by_gen in sorted(lineages.items()):
        curves[li] = [by_gen[g] for g in range(max(by_gen) + 1) if g in by_gen]
    final = None
    fpath = d / "final.json"
    if fpath.exists() or fpath.is_symlink():
        ftext = read_file(fpath)  # a directory, binary or unreadable file: one line
        try:
            final = [float(x) for x in json.loads(ftext)["fitness"]]
        except (ValueError, KeyError, TypeError, RecursionError) as err:
            raise UsageError(f"{fpath}: not a kbt evolve final re-evaluation ({err})") from None
        if not final or not all(math.isfinite(x) for x in final):
            raise UsageError(f"{fpath}: 'fitness' must be a non-empty list of finite numbers")
    return RunData(d.resolve().name or str(d), curves, final)


def fig3(runs: list[RunData], every: int = 5, title: str | None = None):
    """The figure (a matplotlib Figure)."""
    from matplotlib.figure import Figure

    curves = [c for r in runs for c in r.lineages.values()]
    finals = [(r.name, r.final) for r in runs if r.final]
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=(3.2, 1) if finals else (1, 0.0001))
    ax = fig.add_subplot(grid[0, 0])
    n_gen = max(len(c) for c in curves)
    best = [max(c[g] for c in curves if g < len(c)) for g in range(n_gen)]
    ax.plot(range(n_gen), best, color="tab:blue", lw=1.6, label=f"max over {len(curves)} lineage(s)")
    if len(curves) > 1:
        at = list(range(0, n_gen, every))
        data = [[c[g] for c in curves if g < len(c)] for g in at]
        ax.boxplot(data, positions=at, widths=max(every * 0.6, 0.8), manage_ticks=False,
                   flierprops={"markersize": 2.5}, medianprops={"color": "tab:orange"})
        ax.plot([], [], color="tab:orange", label=f"lineage maxima (box every {every} gens)")
    ax.set_xlim(-1, n_gen)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (max of population)")
    top = max([*best, *(x for _, f in finals for x in f)]) * 1.05 or 1.0
    ax.set_ylim(0, top)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(_literal(title or "Evolution"), fontsize=10)
    if finals:
        ax2 = fig.add_subplot(grid[0, 1])
        ax2.set_ylim(0, top)
        ax2.boxplot([f for _, f in finals], tick_labels=[f"{_literal(_short(n))}\nn={len(f)}" for n, f in finals],
                    flierprops={"markersize": 2.5}, medianprops={"color": "tab:orange"})
        means = [sum(f) / len(f) for _, f in finals]
        ax2.plot(range(1, len(finals) + 1), means, "D", color="tab:blue", markersize=4, label="mean")
        ax2.set_title("fittest individual, re-evaluated", fontsize=10)
        ax2.grid(alpha=0.3, axis="y")
        ax2.legend(loc="lower right", fontsize=8)
        ax2.tick_params(axis="x", labelsize=8)
    return fig


def _literal(text: str) -> str:
    """`text` shown as written: a '$' would start matplotlib's mathtext (and bad mathtext is an error)."""
    return text.replace("$", r"\$")


def _short(name: str) -> str:
    return name if len(name) <= 14 else name[:13] + "…"


def write_fig3(run_dirs: list[str | Path], out: str | Path, every: int = 5, title: str | None = None) -> None:
    out = Path(out)
    fmt = out.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise UsageError(f"{out}: the picture's format comes from its name: .png, .svg or .pdf")
    if every < 1:
        raise UsageError(f"--every must be at least 1, got {every}")
    check_writable(out)
    import matplotlib

    runs = [load_run(d) for d in run_dirs]
    buf = io.BytesIO()
    # No date and a fixed id salt keep SVG/PDF output byte-identical from run to run.
    meta = {"Date": None} if fmt in ("svg", "pdf") else {}
    with matplotlib.rc_context({"svg.hashsalt": "kbt"}):
        fig3(runs, every, title).savefig(buf, format=fmt, dpi=150, metadata=meta)
    write_atomic(out, buf.getvalue())

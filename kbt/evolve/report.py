"""kbt report: the paper's Table 4 for evolution runs, one row per lineage.

For each lineage of each run directory: the lineage's best individual (the
fittest of its last population, the one `kbt evolve` re-evaluates), its
fitness during evolution and the generation it was found (first evaluated),
its re-evaluation (mean, sample sd and standard error of the mean over the
final runs), its size before and after `kbt simplify` (nodes, bytes,
depth) and which blackboard entries and node kinds the simplified tree uses
(the paper's X marks: "usage is after redundant or unreachable nodes have
been removed").  An entry is used if a comparison reads it or a `set`
writes it.

Everything is read from the run's checkpoint.json (validated by its schema);
`reevaluate` adds the missing re-evaluations to a finished run, lineage by
lineage, each checkpointed, so an interrupted re-evaluation continues where
it stopped.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from pathlib import Path

from ..errors import UsageError
from ..nodes import Compare, Decorator, Entry, Prob, Repeat, Sel, Seq, Set, walk
from ..parse import parse_tree
from ..simplify import Size, simplify

ENTRY_COLUMNS = tuple(range(1, 10))  # scratchpad .. delta_dist_nest (motors cannot be read or set)
KINDS = (("seq", Seq), ("sel", Sel), ("prob", Prob), ("repeat", Repeat), ("if", Compare), ("set", Set),
         ("dec", Decorator))


def usage(tree) -> tuple[list[int], list[str]]:
    """(blackboard entries read or written, node kinds) of `tree`."""
    entries, kinds = set(), set()
    for n in walk(tree):
        if isinstance(n, Compare):
            entries.update(o.index for o in (n.left, n.right) if isinstance(o, Entry))
        elif isinstance(n, Set):
            entries.add(n.entry)
        for name, cls in KINDS:
            if isinstance(n, cls):
                kinds.add(name)
    return sorted(entries), [name for name, _ in KINDS if name in kinds]


def lineage_rows(run_dir: str | Path) -> list[dict]:
    """One row per lineage of the run in `run_dir` (unsorted: lineage order)."""
    from .run import CHECKPOINT, Evolution
    from .schema import load_checkpoint

    run_dir = Path(run_dir)
    data = load_checkpoint(run_dir / CHECKPOINT)
    if data["generation"] < 0:
        raise UsageError(f"{run_dir}: the run has no complete generation yet")
    ev = Evolution.resume(run_dir, _NoEvaluator())
    final = {e["lineage"]: e for e in (ev.final or {}).get("lineages", [])}
    old = ev.final or {}
    rows = []
    for lin in ev.lineages:
        best = ev.lineage_best(lin)
        tree = parse_tree(best.tree, f"{run_dir}: lineage {lin.index}")
        simple = simplify(tree)
        entries, kinds = usage(simple)
        runs = None
        e = final.get(lin.index)
        if e is not None and e["tree"] == best.tree:
            runs = e["fitness"]
        elif old.get("tree") == best.tree and "lineages" not in old:
            runs = old["fitness"]  # a run from before per-lineage re-evaluations
        history_max = max(r["max"] for r in lin.history)
        rows.append({
            "run": str(run_dir), "strategy": ev.config.strategy, "lineage": lin.index,
            "fitness": best.fitness, "generation": best.generation, "tree": best.tree,
            "history_max": history_max,
            "final_runs": len(runs) if runs is not None else 0,
            "mean": statistics.fmean(runs) if runs else None,
            "sd": statistics.stdev(runs) if runs and len(runs) > 1 else (0.0 if runs else None),
            "sem": (statistics.stdev(runs) / math.sqrt(len(runs))) if runs and len(runs) > 1 else
            (0.0 if runs else None),
            "before": Size.of(tree).as_dict(), "after": Size.of(simple).as_dict(),
            "entries": entries, "kinds": kinds,
            "simplified": _compact(simple),
            "simulations": sum(int(r["simulations"]) for r in lin.history),
        })
    return rows


def _compact(tree) -> str:
    from ..format import format_tree

    return format_tree(tree, compact=True).rstrip("\n")


def ranked(rows: list[dict], by: str = "fitness") -> list[dict]:
    """Rows best first by `by` ("fitness": during evolution, "mean": re-evaluated), ties by run, lineage."""
    def key(r):
        v = r[by]
        return (-(v if v is not None else -math.inf), r["run"], r["lineage"])

    out = sorted(rows, key=key)
    return [{"rank": i + 1, **r} for i, r in enumerate(out)]


def summary(rows: list[dict]) -> dict:
    means = [r["mean"] for r in rows if r["mean"] is not None]
    return {"lineages": len(rows), "reevaluated": len(means),
            "best_fitness": max(r["fitness"] for r in rows) if rows else None,
            "best_mean": max(means) if means else None,
            "median_mean": statistics.median(means) if means else None,
            "simulations": sum(r["simulations"] for r in rows)}


def _num(v, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _size(r: dict, k: str) -> str:
    return f"{r['before'][k]}/{r['after'][k]}"


def table_columns(multi: bool, marks: bool = True) -> list[str]:
    """Column titles; `marks`: one X column per entry and kind (Markdown), else two lists (terminal)."""
    cols = ["rank"] + (["run"] if multi else []) + ["lin", "fitness", "gen", "re-eval", "sd", "sem",
                                                    "nodes", "bytes", "depth"]
    if not marks:
        return cols + ["entries", "kinds"]
    return cols + [str(e) for e in ENTRY_COLUMNS] + [k.upper() for k, _ in KINDS]


def table_cells(r: dict, multi: bool, marks: bool = True) -> list[str]:
    cells = [str(r["rank"])] + ([r["run"]] if multi else []) + [
        str(r["lineage"]), _num(r["fitness"]), str(r["generation"]), _num(r["mean"]), _num(r["sd"]),
        _num(r["sem"]), _size(r, "nodes"), _size(r, "bytes"), _size(r, "depth")]
    if not marks:
        return cells + [" ".join(str(e) for e in r["entries"]), " ".join(k.upper() for k in r["kinds"])]
    cells += ["X" if e in r["entries"] else "" for e in ENTRY_COLUMNS]
    cells += ["X" if k in r["kinds"] else "" for k, _ in KINDS]
    return cells


LEGEND = ("fitness: the lineage best's fitness during evolution; gen: the generation it was found; "
          "re-eval/sd/sem: its re-evaluation (mean, sample sd, standard error); nodes/bytes/depth: before/"
          "after kbt simplify; 1-9: blackboard entries the simplified tree reads or writes (1 scratchpad, "
          "2 send_signal, 3 received_signal, 4 detected_food, 5 carrying_food, 6 density, 7 delta_density, "
          "8 delta_dist_food, 9 delta_dist_nest); SEQ..DEC: node kinds it uses (IF: comparisons, "
          "DEC: successd/failured)")


def markdown(rows: list[dict], multi: bool) -> str:
    cols = table_columns(multi)
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        cells = [c.replace("|", "\\|") for c in table_cells(r, multi)]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n\n" + LEGEND + "\n"


class _NoEvaluator:
    """Reading a run simulates nothing."""

    description = "nothing"

    def map(self, *args, **kwargs):  # pragma: no cover - never called
        raise AssertionError("kbt report without --reevaluate simulates nothing")

    def close(self) -> None:
        pass


def reevaluate(run_dir: str | Path, runs: int | None, evaluator, progress=None,
               should_stop: Callable[[], int] | None = None) -> int:
    """Re-evaluate every lineage's best of the finished run in `run_dir` (missing ones only).

    `runs`: simulations per tree (None: the run's own --final-runs, 200 if it had none).
    The caller holds the run's lock.  Returns the number of lineages re-evaluated now.
    """
    from .run import Evolution

    ev = Evolution.resume(run_dir, evaluator, progress, should_stop)
    ev.resume_command = f"kbt report --reevaluate {run_dir}"
    if not ev.evolved:
        raise UsageError(f"{run_dir}: the run is not finished (generation {ev.generation + 1} of "
                         f"{ev.config.generations}): continue it with kbt evolve --resume {run_dir}")
    n = runs if runs is not None else (ev.config.final_runs or 200)
    before = {(e["lineage"], e["runs"]) for e in (ev.final or {}).get("lineages", [])}
    complete = ev.final_complete and "lineages" in ev.final and all(
        (lin.index, n) in before for lin in ev.lineages) and ev.final["runs"] == n
    if complete:
        return 0
    ev.reevaluate(n)
    return sum(1 for lin in ev.lineages if (lin.index, n) not in before)

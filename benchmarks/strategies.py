"""Search strategies of `kbt evolve` side by side at an equal simulation budget.

Each strategy runs the same lineages (same run seed, so the same initial
populations and evaluation seeds) with `--max-simulations BUDGET`: no
generation starts that could take its evolution past the budget, so every
strategy uses at most BUDGET simulations (fewer when exact savings apply,
the same for all).  Every lineage's best is then re-evaluated over
--final-runs simulations (`kbt evolve` does that at the end).

Reported per strategy: the best and the median of the lineages' re-evaluated
bests, each with a bootstrap 95% confidence interval (lineages resampled
with replacement, 10000 resamples, fixed seed), the generations reached and
the simulations used (evolution + re-evaluation).

Runs are resumable: rerunning the same command continues unfinished run
directories (`kbt evolve --resume`) and reuses finished ones.

    nice -n 19 python benchmarks/strategies.py --out runs/strategies --lineages 4 \\
        --budget 6000 --population 16 --test-length 60 --final-runs 50 --parallel
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def bootstrap(values: list[float], stat, n: int = 10000, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of `stat` over resamples of `values`."""
    rng = np.random.default_rng(seed)
    arr = np.asarray(values, dtype=float)
    idx = rng.integers(0, len(arr), size=(n, len(arr)))
    stats = np.array([stat(arr[i]) for i in idx])
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return float(lo), float(hi)


def command(args, strategy: str, out: Path) -> list[str]:
    cmd = [sys.executable, "-m", "kbt", "evolve"]
    if (out / "checkpoint.json").exists():
        return cmd + ["--resume", str(out), "-q", "--workers", str(args.workers)]
    cmd += ["-o", str(out), "-q", "--strategy", strategy, "--lineages", str(args.lineages),
            "--population", str(args.population), "--generations", str(args.generations),
            "--max-simulations", str(args.budget), "--final-runs", str(args.final_runs),
            "--seed", str(args.seed), "--workers", str(args.workers)]
    if args.test_length:
        cmd += ["--test-length", str(args.test_length)]
    if args.world:
        cmd += ["--world", args.world]
    if args.sims:
        cmd += ["--sims", str(args.sims)]
    return cmd


def summarise(strategy: str, out: Path) -> dict:
    from kbt.evolve.report import lineage_rows
    from kbt.evolve.schema import load_checkpoint

    rows = lineage_rows(out)
    means = [r["mean"] for r in rows if r["mean"] is not None]
    ckpt = load_checkpoint(out / "checkpoint.json")
    final_sims = sum(e["runs"] for e in (ckpt["final"] or {}).get("lineages", []))
    evo = sum(r["simulations"] for r in rows)
    saved = sum(int(h.get("saved", 0)) for lin in ckpt["lineages"] for h in lin["history"])
    res = {"strategy": strategy, "lineages": len(rows), "reevaluated": len(means),
           "generations": ckpt["generation"] + 1, "evolution_simulations": evo, "saved_simulations": saved,
           "final_simulations": final_sims, "evolution_best": [r["fitness"] for r in rows],
           "reevaluated_bests": means}
    if means:
        res |= {"best": max(means), "best_ci": bootstrap(means, np.max),
                "median": statistics.median(means), "median_ci": bootstrap(means, np.median)}
    return res


def table(results: list[dict], args) -> str:
    head = ("| strategy | lineages | generations | best re-evaluated [95% CI] | median re-evaluated [95% CI] "
            "| simulations (evolution + re-evaluation) | saved by exact savings |")
    out = [head, "|---|---|---|---|---|---|---|"]
    for r in results:
        if "best" not in r:
            out.append(f"| {r['strategy']} | {r['lineages']} | {r['generations']} | (not re-evaluated) | | "
                       f"{r['evolution_simulations']} | {r['saved_simulations']} |")
            continue
        out.append(f"| {r['strategy']} | {r['lineages']} | {r['generations']} | {r['best']:.4f} "
                   f"[{r['best_ci'][0]:.4f}, {r['best_ci'][1]:.4f}] | {r['median']:.4f} "
                   f"[{r['median_ci'][0]:.4f}, {r['median_ci'][1]:.4f}] | "
                   f"{r['evolution_simulations']} + {r['final_simulations']} | {r['saved_simulations']} |")
    world = f"world {args.world}" if args.world else "the paper's world"
    if args.test_length:
        world += f" with test_length {args.test_length:g} s"
    out.append("")
    out.append(f"Budget {args.budget} simulations of evolution per strategy, {args.lineages} lineages of "
               f"{args.population}, {world}, seed {args.seed}; each lineage's best re-evaluated over "
               f"{args.final_runs} simulations.")
    return "\n".join(out) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/strategies", help="parent of the run directories")
    p.add_argument("--strategies", default="paper,noise,islands")
    p.add_argument("--lineages", type=int, default=10)
    p.add_argument("--population", type=int, default=25)
    p.add_argument("--budget", type=int, required=True, help="simulations of evolution per strategy")
    p.add_argument("--generations", type=int, default=10000, help="upper bound; the budget ends the runs")
    p.add_argument("--final-runs", type=int, default=200)
    p.add_argument("--test-length", type=float, default=None)
    p.add_argument("--sims", type=int, default=None)
    p.add_argument("--world", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="per strategy")
    p.add_argument("--parallel", action="store_true", help="run the strategies at the same time")
    p.add_argument("--report-only", action="store_true", help="only tabulate existing run directories")
    p.add_argument("--reuse", action="append", default=[], metavar="STRATEGY=RUN_DIR",
                   help="tabulate this finished run for STRATEGY instead of running it (e.g. the paper's "
                        "25-lineage reproduction, paper=runs/paper25); repeatable")
    args = p.parse_args()

    base = Path(args.out)
    base.mkdir(parents=True, exist_ok=True)
    strategies = args.strategies.split(",")
    reuse = {}
    for item in args.reuse:
        name, sep, path = item.partition("=")
        if not sep or not path:
            p.error(f"--reuse {item!r}: expected STRATEGY=RUN_DIR")
        reuse[name] = Path(path)
        if name not in strategies:
            strategies.append(name)
    dirs = {s: reuse.get(s, base / s) for s in strategies}
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.time()
    if not args.report_only:
        procs = []
        for s in strategies:
            if s in reuse:
                continue
            cmd = command(args, s, base / s)
            print("$", " ".join(cmd), flush=True)
            proc = subprocess.Popen(cmd, env=env)
            if args.parallel:
                procs.append((s, proc))
            elif proc.wait() != 0:
                print(f"{s}: kbt evolve exited {proc.returncode}", file=sys.stderr)
                return 1
        for s, proc in procs:
            if proc.wait() != 0:
                print(f"{s}: kbt evolve exited {proc.returncode}", file=sys.stderr)
                return 1
    results = [summarise(s, dirs[s]) for s in strategies]
    text = table(results, args)
    (base / "strategies.json").write_text(json.dumps({"args": vars(args), "results": results,
                                                      "wall_seconds": round(time.time() - t0, 1)}, indent=1))
    (base / "strategies.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

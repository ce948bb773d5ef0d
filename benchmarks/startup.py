"""kbt's start-up: whole `kbt sim` processes of two source trees, and what a process spends before simulating.

    python benchmarks/startup.py [--repeat 10] [--base /work/main] [--tree trees/paper_fig5.bt]
                                 [--phases]

Whole processes: `python -m kbt sim TREE --runs 1` and `--runs 10` (and the bare interpreter,
`python -c pass`; and the same 10 simulations in process, after a first that loads the core), CPU seconds (user + sys) of the child, min and median of --repeat, this tree
(the one holding this script) and --base alternated run by run, each on PYTHONPATH, from its
own folder, with bytecode caching (as an installed kbt runs; PYTHONDONTWRITEBYTECODE is dropped).
On a shared machine take the minima.

--phases: in fresh processes of this tree, the CPU milliseconds (min of --repeat) of each step
`kbt sim` takes before and after simulating, imports and work, one after the other.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PHASES = """
import time, sys
t = [time.process_time()]
def mark(): t.append(time.process_time())
import dataclasses; mark()
import kbt.nodes; mark()
import kbt.treecache, kbt.io; mark()
from kbt.sim.world import World; mark()
from kbt.sim import native; from kbt.sim.parallel import simulate_many; mark()
tree = kbt.io.read_tree(sys.argv[1]); mark()
world = World.resolve(()); mark()
native.library(); mark()
native._tree_image(tree); mark()
r = native.run(tree, world, 0, 0); mark()
from kbt.sim.report import summary; from kbt.resources import resources; summary([r]); resources(tree); mark()
import click; mark()
import kbt.cli, kbt.cli.sim; mark()
print(" ".join(f"{1000 * (b - a):.3f}" for a, b in zip(t, t[1:])))
"""
# The same 10 simulations in process, after one that loads the core: what issue 9 compares the whole process with.
IN_PROCESS = """
import sys, time
from kbt.io import read_tree
from kbt.sim import World, simulate
tree, world = read_tree(sys.argv[1]), World()
simulate(tree, world, 0, [0])
t = time.process_time()
simulate(tree, world, 0, range(10))
print(time.process_time() - t)
"""
PHASE_NAMES = ("import dataclasses (inspect)", "import kbt.nodes", "import kbt.treecache, kbt.io",
               "import kbt.sim.world (engine, presets)", "import kbt.sim.native, parallel (ctypes)",
               "read_tree (tree cache)", "World.resolve(())", "native.library() (key, load)",
               "_tree_image (encode, resources)", "one run (paper's world)", "summary, resources",
               "import click", "import kbt.cli, kbt.cli.sim")


def env_for(path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(path)
    return env


def cpu_of(cmd: list[str], cwd: Path) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, cwd=cwd, env=env_for(cwd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--base", type=Path, help="another kbt source tree to alternate with")
    ap.add_argument("--tree", default="trees/paper_fig5.bt")
    ap.add_argument("--phases", action="store_true")
    args = ap.parse_args()
    py = sys.executable
    if args.phases:
        best = None
        for _ in range(args.repeat):
            r = subprocess.run([py, "-c", PHASES, args.tree], cwd=ROOT, env=env_for(ROOT), capture_output=True,
                               text=True, check=True)
            ms = [float(x) for x in r.stdout.split()]
            best = ms if best is None else [min(a, b) for a, b in zip(best, ms)]
        for name, ms in zip(PHASE_NAMES, best):
            print(f"{ms:7.2f} ms  {name}")
        return
    trees = {"this": ROOT, **({"base": args.base.resolve()} if args.base else {})}
    commands = {"--runs 1": ["-m", "kbt", "sim", args.tree, "--runs", "1"],
                "--runs 10": ["-m", "kbt", "sim", args.tree, "--runs", "10"], "bare": ["-c", "pass"]}
    for path in trees.values():  # fill kbt's caches (the core, the parsed tree, bytecode)
        cpu_of([py, *commands["--runs 1"]], path)
    times: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.repeat):
        for cname, cmd in commands.items():
            for tname, path in trees.items():
                times.setdefault((cname, tname), []).append(cpu_of([py, *cmd], path))
        r = subprocess.run([py, "-c", IN_PROCESS, args.tree], cwd=ROOT, env=env_for(ROOT), capture_output=True,
                           text=True, check=True)
        times.setdefault(("in-process 10 runs", "this"), []).append(float(r.stdout))
    for (cname, tname), ts in times.items():
        ts.sort()
        print(f"{cname:10s} {tname:5s} min {ts[0]:.3f} s  median {ts[len(ts) // 2]:.3f} s CPU ({len(ts)} runs)")
    inner = min(times[("in-process 10 runs", "this")])
    for tname in trees:
        print(f"whole --runs 10 / in-process, {tname}: {min(times[('--runs 10', tname)]) / inner:.2f}x (minima)")


if __name__ == "__main__":
    main()

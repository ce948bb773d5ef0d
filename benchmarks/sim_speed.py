"""Simulator speed: kbt's engine against the pymunk engine (the baseline), in one invocation.

    python benchmarks/sim_speed.py [TREE] [--repeat 3] [--runs 10] [--robots 25,100,400,1024]
                                   [--sweep-length 60] [--no-process]

r_acc = robots x simulated seconds / seconds (the paper's measure; its
simulator reached about 8e4).  Every figure is CPU seconds of one core, best
of --repeat, the two engines interleaved so that load from other processes
hits both alike; ratios are against the pymunk engine measured here.

1. In-process, the paper's workload (TREE, default trees/paper_fig5.bt; --runs
   simulations x 25 robots x 300 s), after a warm-up that builds or loads each
   engine (the C core, numba's kernels): the marginal cost of simulating.
2. Swarm size (--robots, square start grids, --runs arenas x --sweep-length s):
   r_acc per engine, and kbt's figure against its own at the first size
   (linear cost keeps it at 1), with the work each robot-step holds in kbt's
   runs: contacts solved and messages received (in a small square grid most
   robots are at its edge, with fewer neighbours to touch and hear).
3. Whole processes (unless --no-process): `python -m kbt sim TREE --runs 10`
   and `--runs 1` per engine (the issue's command for the default engine,
   `--world` with a one-line TOML file for the other), start-up included,
   against the in-process time of the same simulations.  Children run as an installed kbt does: with
   bytecode caching (PYTHONDONTWRITEBYTECODE, which some sandboxes set, is
   dropped for them) and after one untimed run that fills kbt's caches (the
   core, the parsed tree); that first run is printed too.  The bare
   interpreter (`python -c pass`, site and .pth files included) is timed the
   same way: whole / in-process cannot go below (bare + in-process) /
   in-process, printed as the floor; and `python -S -c pass`, to show how much
   of the bare figure is `site` (site-packages' .pth files run at start-up).
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kbt.io import read_tree
from kbt.sim import World, native, simulate

ENGINES = ("kbt", "pymunk")
SWEEP_CPU = 1.0  # seconds of kbt's CPU time each swarm size's best is taken over, at least


def cpu(f) -> float:
    t = time.process_time()
    f()
    return time.process_time() - t


def best(fs: dict, repeat: int) -> dict:
    """Best CPU time of each callable, interleaved `repeat` times."""
    out = {k: math.inf for k in fs}
    for _ in range(repeat):
        for k, f in fs.items():
            out[k] = min(out[k], cpu(f))
    return out


def grid_world(physics: str, robots: int, length: float, runs: int) -> World:
    side = math.isqrt(robots)
    if side * side != robots:
        raise SystemExit(f"--robots: {robots} is not a square (start grids are square)")
    return World(physics=physics, grid_cols=side, grid_rows=side, test_length=length, batch=runs)


def process_time(args: list[str], env: dict, module: bool = True) -> tuple[float, float]:
    """(wall, cpu) seconds of a child process: `python -m kbt ARGS` (or `python ARGS`)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, *(["-m", "kbt"] if module else []), *args], check=True, capture_output=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree", nargs="?", default=str(ROOT / "trees/paper_fig5.bt"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--robots", default="25,100,400,1024")
    ap.add_argument("--sweep-length", type=float, default=60.0)
    ap.add_argument("--no-process", action="store_true")
    args = ap.parse_args()
    tree = read_tree(args.tree)
    runs = range(args.runs)

    # 1. The paper's workload, in process.
    worlds = {e: World(physics=e, batch=args.runs) for e in ENGINES}
    for w in worlds.values():
        simulate(tree, w, 0, runs)  # warm-up: build or load the C core, load numba's kernels
    t = best({e: (lambda w=w: simulate(tree, w, 0, runs)) for e, w in worlds.items()}, args.repeat)
    w = worlds["kbt"]
    rs = args.runs * w.n_robots * w.test_length
    print(f"tree: {args.tree}")
    print(f"1. in process: {args.runs} simulations x {w.n_robots} robots x {w.test_length:g} s, CPU s, "
          f"best of {args.repeat}")
    for e in ENGINES:
        print(f"   {e:7} {t[e]:7.3f} s  r_acc {rs / t[e]:8.3g}  ({t['pymunk'] / t[e]:.2f}x pymunk)")

    # 2. Swarm size.
    sizes = [int(s) for s in args.robots.split(",")]
    print(f"2. swarm size: {args.runs} arenas x {args.sweep_length:g} s, r_acc (CPU), best of "
          f"{max(1, args.repeat - 1)} (kbt: of as many as fill {SWEEP_CPU:g} s, at least that)")
    print(f"   {'robots':>6} {'kbt':>9} {'pymunk':>9} {'kbt/pymunk':>10} {'kbt vs first':>12} "
          f"{'contacts':>9} {'heard':>7}  (per robot-step)")
    first = None
    for n in sizes:
        ws = {e: grid_world(e, n, args.sweep_length, args.runs) for e in ENGINES}
        simulate(tree, ws["kbt"], 0, range(1))
        ts = best({e: (lambda w=w: simulate(tree, w, 0, runs)) for e, w in ws.items()}, max(1, args.repeat - 1))
        # small swarms take a few hundredths of a second: more repetitions, for a best that is not noise
        extra = min(50, math.ceil(SWEEP_CPU / max(ts["kbt"], 1e-3))) - max(1, args.repeat - 1)
        if extra > 0:
            ts["kbt"] = min(ts["kbt"], best({"kbt": lambda w=ws["kbt"]: simulate(tree, w, 0, runs)}, extra)["kbt"])
        r = {e: args.runs * n * args.sweep_length / ts[e] for e in ENGINES}
        first = first or r["kbt"]
        contacts = heard = 0
        for i in runs:
            native.run(tree, ws["kbt"], 0, i)
            contacts += native.last_contacts
            heard += native.last_receptions
        robot_steps = args.runs * n * ws["kbt"].n_steps
        print(f"   {n:6d} {r['kbt']:9.3g} {r['pymunk']:9.3g} {r['kbt'] / r['pymunk']:10.2f} "
              f"{r['kbt'] / first:12.2f} {contacts / robot_steps:9.3f} {heard / robot_steps:7.3f}", flush=True)

    if args.no_process:
        return
    # 3. Whole processes, start-up included.
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    print(f"3. whole process `python -m kbt sim {Path(args.tree).name} --runs N` (the default engine; another "
          f"with `--world physics.toml`), wall / CPU s, best of {args.repeat}, against in-process CPU")
    with tempfile.TemporaryDirectory() as tmp:
        for e in ENGINES:
            toml = Path(tmp) / f"{e}.toml"
            toml.write_text(f'physics = "{e}"\n')
            # the command for the default engine; a world file selects the other
            extra = [] if e == World().physics else ["--world", str(toml)]
            for n in (1, 10):
                first = process_time(["sim", args.tree, "--runs", str(n), *extra], env)
                print(f"   {e:7} --runs {n:2d}: first run {first[0]:6.2f} s wall, {first[1]:6.2f} s CPU (untimed "
                      "warm-up)", flush=True)
            # in-process and whole-process samples interleaved, so that a slower minute hits both
            ins: dict[int, list[float]] = {1: [], 10: []}
            outs: dict[int, list[tuple[float, float]]] = {1: [], 10: []}
            for _ in range(args.repeat):
                for n in (1, 10):
                    ins[n].append(cpu(lambda n=n, e=e: simulate(tree, World(physics=e), 0, range(n))))
                    outs[n].append(process_time(["sim", args.tree, "--runs", str(n), *extra], env))
            inproc = {n: min(ins[n]) for n in ins}
            whole = {n: (min(s[0] for s in outs[n]), min(s[1] for s in outs[n])) for n in outs}
            for n in (10, 1):
                med = statistics.median(s[1] for s in outs[n]) / statistics.median(ins[n])
                print(f"   {e:7} --runs {n:2d}: {whole[n][0]:6.2f} s wall, {whole[n][1]:6.2f} s CPU; in process "
                      f"{inproc[n]:6.3f} s; whole/in-process {whole[n][1] / inproc[n]:5.2f} (CPU, minima; "
                      f"{med:.2f} of medians)")
            print(f"   {e:7} --runs 1 / --runs 10 whole process: {whole[1][1] / whole[10][1]:.2f} (CPU), "
                  f"{whole[1][0] / whole[10][0]:.2f} (wall)")
            bare = [process_time(["-c", "pass"], env, module=False) for _ in range(args.repeat)]
            bare_cpu = min(s[1] for s in bare)
            print(f"   {e:7} bare `python -c pass`: {min(s[0] for s in bare):.2f} s wall, {bare_cpu:.2f} s CPU; "
                  f"floor of whole/in-process at --runs 10: {(bare_cpu + inproc[10]) / inproc[10]:.2f}; "
                  f"kbt's own start-up: {whole[10][1] - inproc[10] - bare_cpu:.2f} s CPU", flush=True)
            # the share of `site` (site-packages and its .pth files, which some environments load heavily)
            no_site = min(process_time(["-S", "-c", "pass"], env, module=False)[1] for _ in range(args.repeat))
            print(f"   {e:7} of the bare interpreter's CPU, `site` (site-packages, .pth files): "
                  f"{bare_cpu - no_site:.2f} s (`python -S -c pass`: {no_site:.2f} s)", flush=True)


if __name__ == "__main__":
    main()

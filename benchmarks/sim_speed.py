"""Simulator speed: kbt's engine against the pymunk engine (the baseline), in one invocation.

    python benchmarks/sim_speed.py [TREE] [--repeat 3] [--runs 10] [--robots 25,100,400,1024]
                                   [--sweep-length 60] [--no-process] [--baseline REV | --no-baseline]

r_acc = robots x simulated seconds / seconds (the paper's measure; its
simulator reached about 8e4).  Every figure is CPU seconds of one core, best
of --repeat, the two engines interleaved so that load from other processes
hits both alike; ratios are against the pymunk engine measured here.

1. In-process, the paper's workload (TREE, default trees/paper_fig5.bt; --runs
   simulations x 25 robots x 300 s), after a warm-up that builds or loads each
   engine (the C core, numba's kernels): the marginal cost of simulating.
   Unless --no-baseline, also the same workload on kbt as it was when issue 9
   was filed (--baseline, default 25e9479: the pymunk engine with numba's
   kernels, extracted from git into a cache directory and run in a child
   process that times its own CPU), interleaved with the others.  The issue
   measured that code at r_acc 2.3e5 on this machine and asked for 5e5, 2.17x
   it: this host's speed has since varied by 2x, so the target is checked as
   that ratio in the same invocation, as well as in absolute terms.
2. Swarm size (--robots, square start grids, --runs arenas x --sweep-length s),
   the sizes interleaved round by round, kbt's samples of one length at every
   size (small swarms' runs repeated): r_acc per engine, and kbt's figure against its own at the first size
   (linear cost keeps it at 1), with the work each robot-step holds in kbt's
   runs: contacts solved and messages received (in a small square grid most
   robots are at its edge, with fewer neighbours to touch and hear).
3. Whole processes (unless --no-process): `kbt sim TREE --runs 10` (the
   console script beside this interpreter, else `python -m kbt`)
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
import io
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kbt.io import read_tree
from kbt.sim import World, native, simulate

ENGINES = ("kbt", "pymunk")
SWEEP_CPU = 1.0  # kbt's CPU seconds per swarm size, at least (its samples at least SWEEP_CPU / rounds long)
# main when issue 9 was filed (2026-12-15 03:23 UTC), the issue's r_acc for it on this machine then, its target
ISSUE_REV, ISSUE_R_ACC, ISSUE_TARGET = "25e9479", 2.3e5, 5e5

# The baseline's child: the workload after a warm-up, once per line read, printing its own CPU seconds.
CHILD = """
import sys, time
from kbt.io import read_tree
from kbt.sim import World, simulate
tree, runs = read_tree(sys.argv[1]), range(int(sys.argv[2]))
world = World(batch=len(runs))  # (that code simulates whole batches)
simulate(tree, world, 0, runs)
print("ready", flush=True)
for _ in sys.stdin:
    t = time.process_time()
    simulate(tree, world, 0, runs)
    print(time.process_time() - t, flush=True)
"""


def cpu(f) -> float:
    """CPU seconds of f(), or what f returns if it is a number (a child's own timing)."""
    t = time.process_time()
    own = f()
    return own if isinstance(own, float) else time.process_time() - t


def best(fs: dict, repeat: int) -> dict:
    """Best CPU time of each callable, interleaved `repeat` times."""
    out = {k: math.inf for k in fs}
    for _ in range(repeat):
        for k, f in fs.items():
            out[k] = min(out[k], cpu(f))
    return out


class Baseline:
    """kbt at git revision REV, in a child process: `run()` simulates the workload once, returns its CPU s."""

    def __init__(self, rev: str, tree: str, runs: int):
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                             check=False, capture_output=True, text=True).stdout.strip()
        if not sha:
            raise LookupError(f"revision {rev} is not in {ROOT}'s git history")
        self.sha = sha
        # extracted once (numba's kernels are cached beside its sources), renamed into place when whole
        home = Path(os.environ.get("KBT_CACHE_DIR") or Path(tempfile.gettempdir()) / "kbt-bench") / f"rev-{sha[:12]}"
        if not home.is_dir():
            data = subprocess.run(["git", "-C", str(ROOT), "archive", sha], capture_output=True, check=True).stdout
            home.parent.mkdir(parents=True, exist_ok=True)
            part = Path(tempfile.mkdtemp(prefix=home.name + ".", dir=home.parent))
            with tarfile.open(fileobj=io.BytesIO(data)) as tar:
                # (the "data" filter where this Python has it: 3.11.4 on)
                tar.extractall(part, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
            try:
                part.rename(home)
            except OSError:  # another invocation got there first
                shutil.rmtree(part, ignore_errors=True)
        env = dict(os.environ, PYTHONPATH=str(home), KBT_CACHE_DIR=str(home / ".cache"), OPENBLAS_NUM_THREADS="1")
        self.child = subprocess.Popen([sys.executable, "-c", CHILD, str(Path(tree).resolve()), str(runs)], cwd=home,
                                      env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self.child.stdout.readline().strip() != "ready":
            raise RuntimeError(f"kbt at {rev} did not start (exit {self.child.wait()})")

    def run(self) -> float:
        self.child.stdin.write("go\n")
        self.child.stdin.flush()
        return float(self.child.stdout.readline())

    def close(self) -> None:
        self.child.stdin.close()
        self.child.wait()


def kbt_command() -> list[str]:
    """`kbt` as a user runs it: the console script beside this interpreter if it is this interpreter's."""
    script = Path(sys.executable).with_name("kbt")
    try:
        with open(script, "rb") as f:
            first = f.readline()
    except OSError:
        first = b""
    shebang = os.fsdecode(first[2:].strip()) if first.startswith(b"#!") else ""
    # (pip writes the interpreter's resolved name: python3.11 for a python that links to it)
    if shebang and os.path.dirname(shebang) == os.path.dirname(sys.executable) \
            and os.path.realpath(shebang) == os.path.realpath(sys.executable):
        return [str(script)]
    return [sys.executable, "-m", "kbt"]


def grid_world(physics: str, robots: int, length: float, runs: int) -> World:
    side = math.isqrt(robots)
    if side * side != robots:
        raise SystemExit(f"--robots: {robots} is not a square (start grids are square)")
    return World(physics=physics, grid_cols=side, grid_rows=side, test_length=length, batch=runs)


def process_time(args: list[str], env: dict, module: bool = True) -> tuple[float, float]:
    """(wall, cpu) seconds of a child process: `kbt ARGS` (kbt_command()), or `python ARGS`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([*(kbt_command() if module else [sys.executable]), *args], check=True, capture_output=True, env=env,
                   cwd=ROOT)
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
    ap.add_argument("--baseline", default=ISSUE_REV, metavar="REV",
                    help=f"kbt's git revision to time the workload on as well (default {ISSUE_REV}: issue 9's)")
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args()
    tree = read_tree(args.tree)
    runs = range(args.runs)

    # 1. The paper's workload, in process.
    worlds = {e: World(physics=e, batch=args.runs) for e in ENGINES}
    for w in worlds.values():
        simulate(tree, w, 0, runs)  # warm-up: build or load the C core, load numba's kernels
    timed = {e: (lambda w=w: simulate(tree, w, 0, runs)) for e, w in worlds.items()}
    base = None
    if not args.no_baseline:
        try:
            base = Baseline(args.baseline, args.tree, args.runs)
        except (LookupError, OSError, RuntimeError, subprocess.CalledProcessError) as err:
            print(f"baseline {args.baseline}: skipped ({err})")
        else:
            timed[base.sha] = base.run  # (keyed by the commit: a revision may be named like an engine)
    t = best(timed, args.repeat)
    if base:
        base.close()
    w = worlds["kbt"]
    rs = args.runs * w.n_robots * w.test_length
    print(f"tree: {args.tree}")
    print(f"1. in process: {args.runs} simulations x {w.n_robots} robots x {w.test_length:g} s, CPU s, "
          f"best of {args.repeat}")
    for e in t:
        label = e if e in ENGINES else f"kbt at {base.sha[:7]}"
        print(f"   {label:14} {t[e]:7.3f} s  r_acc {rs / t[e]:8.3g}  ({t['pymunk'] / t[e]:.2f}x pymunk)")
    if base:
        ratio = t[base.sha] / t["kbt"]
        line = f"   kbt against kbt at {base.sha[:7]}: {ratio:.2f}x its r_acc."
        if base.sha.startswith(ISSUE_REV):  # (the issue's figures are of that revision only)
            line += (f"  At {ISSUE_REV} (issue 9's code) the issue measured {ISSUE_R_ACC:.2g} and asked for "
                     f"{ISSUE_TARGET:.2g}, {ISSUE_TARGET / ISSUE_R_ACC:.2f}x; here it ran at "
                     f"{rs / t[base.sha] / ISSUE_R_ACC:.2f} of that {ISSUE_R_ACC:.2g}")
        print(line)

    # 2. Swarm size: every size in every round, so that a slower minute of the host hits all sizes alike (the
    # figure that matters is each size's against the first); and kbt's samples of one length at every size
    # (a sample of a small swarm is as many runs as take as long as one of the largest), so that each
    # minimum is taken over as many samples, each exposed to the host's noise as long.
    sizes = [int(s) for s in args.robots.split(",")]
    rounds = max(1, args.repeat - 1)
    ws = {n: {e: grid_world(e, n, args.sweep_length, args.runs) for e in ENGINES} for n in sizes}
    probe = {}
    for n in sizes:
        simulate(tree, ws[n]["kbt"], 0, range(1))
        probe[n] = cpu(lambda w=ws[n]["kbt"]: simulate(tree, w, 0, runs))
    length = max(max(probe.values()), SWEEP_CPU / rounds)
    reps = {n: max(1, round(length / max(probe[n], 1e-6))) for n in sizes}
    print(f"2. swarm size: {args.runs} arenas x {args.sweep_length:g} s, r_acc (CPU), best of {rounds} rounds, "
          f"each round timing every size (kbt: samples of about {length:.2g} s, a size's runs repeated to fill one)")
    print(f"   {'robots':>6} {'kbt':>9} {'pymunk':>9} {'kbt/pymunk':>10} {'kbt vs first':>12} "
          f"{'contacts':>9} {'heard':>7}  (per robot-step)")

    def sample(w, k: int) -> float:
        t = time.process_time()
        for _ in range(k):
            simulate(tree, w, 0, runs)
        return (time.process_time() - t) / k

    ts = {n: dict.fromkeys(ENGINES, math.inf) for n in sizes}
    for _ in range(rounds):
        for n in sizes:
            for e in ENGINES:
                ts[n][e] = min(ts[n][e], sample(ws[n][e], reps[n] if e == "kbt" else 1))
    first = None
    for n in sizes:
        r = {e: args.runs * n * args.sweep_length / ts[n][e] for e in ENGINES}
        first = first or r["kbt"]
        contacts = heard = 0
        for i in runs:
            native.run(tree, ws[n]["kbt"], 0, i)
            contacts += native.last_contacts
            heard += native.last_receptions
        robot_steps = args.runs * n * ws[n]["kbt"].n_steps
        print(f"   {n:6d} {r['kbt']:9.3g} {r['pymunk']:9.3g} {r['kbt'] / r['pymunk']:10.2f} "
              f"{r['kbt'] / first:12.2f} {contacts / robot_steps:9.3f} {heard / robot_steps:7.3f}", flush=True)

    if args.no_process:
        return
    # 3. Whole processes, start-up included.
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    print(f"3. whole process `{' '.join(Path(a).name for a in kbt_command())} sim {Path(args.tree).name} --runs N` "
          f"(the default engine; another "
          f"with `--world physics.toml`), wall / CPU s, best of {args.repeat}, against in-process CPU")
    with tempfile.TemporaryDirectory() as tmp:
        for e in ENGINES:
            toml = Path(tmp) / f"{e}.toml"
            toml.write_text(f'physics = "{e}"\n')
            # the issue's command for the default engine; a world file selects the other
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

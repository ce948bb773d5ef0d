"""kbt against the authors' own simulator, kilobox: the same trees through both, side by side.

kilobox (github.com/inmo-jang/kilobox, branch bh_tree) is the Box2D 2.3
testbed in which Jones et al. evolved their trees.  It is not a dependency of
kbt and none of its code is in this repository: point this script at a
checkout (a work tree holding Box2D/ and worlds/, or a bare git directory,
from which branch bh_tree is extracted) and it

1. copies the checkout's sources into a build directory (default
   /tmp/kilobox-build/src) and makes two documented edits to the copy:
   - Box2D/Testbed/CMakeLists.txt: `X11` is appended to
     ADDITIONAL_LIBRARIES, without which the bundled freeglut does not link
     on Linux;
   - Box2D/Testbed/Tests/kiloworld.cpp: Kiloworld::Finish prints
     `FOOD_TOTAL n`, the sum over robots of metric() (each Btdisperse robot's
     total_food, the items it delivered), which the headless testbed does
     not print otherwise;
2. builds it: `cmake -DCMAKE_BUILD_TYPE=Release ../Box2D` then
   `nice -n 19 make -j1 Testbed` (Debian packages: cmake libgl1-mesa-dev
   libglu1-mesa-dev libxi-dev libxmu-dev libx11-dev libxrandr-dev
   libxxf86vm-dev); the build is reused while the copied sources are unchanged;
3. for each tree, writes a copy of worlds/evo_forage.world whose btdisperse
   controller string holds the tree, written in kilobox's syntax and in its
   controller's blackboard order (Btdisperse, evokilo1.cpp: 0 motors,
   1 send_signal, 2 scratchpad, 3 detected_food, 4 received_signal, 5 density,
   6 delta_density, 7 delta_dist_food, 8 delta_dist_nest, 9 carrying_food),
   and runs `Testbed -g --seed S world` for seeds first, first + stride, ...
   (stride 100: robot u of seed S draws from mt19937(S + u), kilolib.h:448,
   so seeds closer than 25 share 24 robots' random streams and are not
   independent runs);
4. runs the same tree through kbt (`kbt.sim.simulate`, runs 0..runs-1 of
   --kbt-seed) in the paper's world and in the kilobox preset (when kbt has it)
   and prints both, fitness = food / food_max (kilobox has no memory
   derating; kbt's k is 1 for every tree here and reported).

    python benchmarks/kilobox.py /work/.mirror/inmo-jang+kilobox/repo \\
        trees/paper_fig5.bt trees/forward.bt --runs 200 --json

kilobox runs take about 0.2 s each.  Not part of the test suite.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from kbt.nodes import (
    Compare,
    Const,
    Decorator,
    Entry,
    Fixed,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
)

BRANCH = "bh_tree"
WORLD = "worlds/evo_forage.world"
# kbt's blackboard index -> Btdisperse's (evokilo1.cpp, Btdisperse::loop).
KILOBOX_INDEX = {0: 0, 2: 1, 1: 2, 4: 3, 3: 4, 6: 5, 7: 6, 8: 7, 9: 8, 5: 9}
MOVES = {1: "ml", 2: "mr", 3: "mf"}
FOOD_LINE = re.compile(rb"^FOOD_TOTAL (\d+)$", re.MULTILINE)

CMAKE_OLD = "set (ADDITIONAL_LIBRARIES freeglut_static)"
CMAKE_NEW = "set (ADDITIONAL_LIBRARIES freeglut_static X11)"
FINISH_OLD = '    printf("Sim about to finish\\n");\n'
FINISH_NEW = FINISH_OLD + (
    "    // kbt benchmarks/kilobox.py: the run's food total (sum of the robots' metric()).\n"
    "    { int f = 0; for (int i = 0; i < bots.size(); i++) f += bots[i]->metric();\n"
    '      printf("FOOD_TOTAL %d\\n", f); }\n')


class Untranslatable(ValueError):
    pass


# ----------------------------------------------------------------------
# Trees


def _const(v: float) -> str:
    """A float kilobox's tokenizer reads whole: positional digits, no exponent."""
    import numpy as np

    return np.format_float_positional(np.float32(v), trim="-")


def to_kilobox(node: Node) -> str:
    """`node` in kilobox's tree syntax (btparse.cpp) and Btdisperse's index order."""
    def entry(op) -> str:
        return str(KILOBOX_INDEX[op.index])

    match node:
        case Seq(children=kids) | Sel(children=kids):
            name = "seqm" if isinstance(node, Seq) else "selm"
            if not 2 <= len(kids) <= 4:
                raise Untranslatable(f"kilobox has {name}2..{name}4 only, not {name}{len(kids)}")
            return f"{name}{len(kids)}({','.join(to_kilobox(k) for k in kids)})"
        case Prob(probs=probs, children=kids):
            if not 2 <= len(kids) <= 4:
                raise Untranslatable(f"kilobox has probm2..probm4 only, not probm{len(kids)}")
            args = [_const(p) for p in probs] + [to_kilobox(k) for k in kids]
            return f"probm{len(kids)}({','.join(args)})"
        case Repeat(count=count, child=child):
            return f"repeat({count},{to_kilobox(child)})"
        case Decorator(result=result, child=child):
            return f"{'successd' if result == Status.SUCCESS else 'failured'}({to_kilobox(child)})"
        case Fixed(result=result):
            return "successl()" if result == Status.SUCCESS else "failurel()"
        case Move(motor=motor):
            return f"{MOVES[motor]}()"
        case Compare(op=op, left=Entry() as a, right=Entry() as b):
            return f"{'ifltvar' if op == 'lt' else 'ifgtvar'}({entry(a)},{entry(b)})"
        case Compare(op=op, left=Entry() as a, right=Const(value=k)):
            return f"{'ifltcon' if op == 'lt' else 'ifgtcon'}({entry(a)},{_const(k)})"
        case Compare():
            raise Untranslatable("kilobox compares an entry with an entry or a constant only")
        case Set(entry=w, value=k):
            return f"set({KILOBOX_INDEX[w]},{_const(k)})"
    raise Untranslatable(f"no kilobox node for {node!r}")


def world_with_tree(world_text: str, tree: str) -> str:
    """evo_forage.world with its btdisperse controller's tree replaced by `tree`."""
    new, n = re.subn(r'ctrl "btdisperse[^"]*"', lambda _m: f'ctrl "btdisperse {tree}"', world_text)
    if n != 1:
        raise SystemExit(f"{WORLD}: expected one btdisperse controller, found {n}")
    return new


# ----------------------------------------------------------------------
# Building


def extract(checkout: Path, dest: Path) -> None:
    """Copy kilobox's sources (Box2D/, worlds/) from a work tree or a bare git directory into `dest`."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    if (checkout / "Box2D").is_dir():
        for part in ("Box2D", "worlds"):
            shutil.copytree(checkout / part, dest / part, symlinks=True)
        return
    if (checkout / "HEAD").is_file() and (checkout / "objects").is_dir():
        with tempfile.TemporaryFile() as tar:
            subprocess.run(["git", "--git-dir", str(checkout), "archive", BRANCH, "Box2D", "worlds"],
                           stdout=tar, check=True)
            tar.seek(0)
            with tarfile.open(fileobj=tar) as tf:
                tf.extractall(dest, filter="data")
        return
    raise SystemExit(f"{checkout}: neither a kilobox work tree (no Box2D/) nor a git directory")


def patch(src: Path) -> None:
    """The two edits of the module docstring, each checked to apply exactly once."""
    for rel, old, new in (("Box2D/Testbed/CMakeLists.txt", CMAKE_OLD, CMAKE_NEW),
                          ("Box2D/Testbed/Tests/kiloworld.cpp", FINISH_OLD, FINISH_NEW)):
        path = src / rel
        text = path.read_text()
        if text.count(old) != 1:
            raise SystemExit(f"{path}: the line to edit ({old.strip()!r}) is not there once; "
                             "is this kilobox's bh_tree branch?")
        path.write_text(text.replace(old, new))


def source_digest(src: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(src.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(src)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def build(checkout: Path, work: Path, log=print) -> tuple[Path, Path]:
    """(Testbed binary, world file) built from `checkout` under `work`."""
    src, out = work / "src", work / "build"
    extract(checkout, src)
    patch(src)
    digest = source_digest(src)
    binary = out / "Testbed" / "Testbed"
    stamp = out / "kbt-sources.sha256"
    if binary.exists() and stamp.exists() and stamp.read_text() == digest:
        log(f"kilobox: reusing {binary}")
        return binary, src / WORLD
    out.mkdir(parents=True, exist_ok=True)
    log(f"kilobox: building in {out} (nice -n 19 make -j1; a few minutes)")
    with open(out / "kbt-build.log", "w") as fh:
        subprocess.run(["cmake", "-DCMAKE_BUILD_TYPE=Release", str(src / "Box2D")], cwd=out, stdout=fh,
                       stderr=subprocess.STDOUT, check=True)
        subprocess.run(["nice", "-n", "19", "make", "-j1", "Testbed"], cwd=out, stdout=fh,
                       stderr=subprocess.STDOUT, check=True)
    stamp.write_text(digest)
    return binary, src / WORLD


# ----------------------------------------------------------------------
# Running


def run_kilobox(binary: Path, world: Path, seed: int) -> int:
    """The food total of one headless kilobox run."""
    proc = subprocess.run(["nice", "-n", "19", str(binary), "-g", "--seed", str(seed), str(world)],
                          cwd=world.parent, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, check=False)
    found = FOOD_LINE.findall(proc.stdout)
    if proc.returncode != 0 or len(found) != 1:
        tail = proc.stdout[-400:].decode(errors="replace")
        raise SystemExit(f"kilobox seed {seed}: exit {proc.returncode}, no FOOD_TOTAL line:\n{tail}")
    return int(found[0])


def stats(values: list[float]) -> dict:
    n = len(values)
    sd = statistics.stdev(values) if n > 1 else 0.0
    return {"n": n, "mean": statistics.fmean(values), "sd": sd, "sem": sd / math.sqrt(n) if n else 0.0}


def kbt_worlds(names: list[str]):
    from kbt.sim.world import World

    out = {}
    for name in names:
        if name == "default":
            out[name] = World()
        elif (preset := getattr(World, "preset", None)) is not None:
            out[name] = preset(name)
        else:
            print(f"kbt: this kbt has no world presets; skipping '{name}'", file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkout", type=Path,
                    help="a kilobox work tree, or a bare git directory (branch bh_tree)")
    ap.add_argument("trees", nargs="+", help="kbt tree files")
    ap.add_argument("--runs", type=int, default=200, help="runs per tree and simulator [200]")
    ap.add_argument("--first-seed", type=int, default=1, help="kilobox's first seed [1]")
    ap.add_argument("--seed-stride", type=int, default=100,
                    help="kilobox seeds first, first+stride, ... [100]: robot u of seed S draws from "
                         "mt19937(S + u), so seeds closer than the 25 robots share random streams")
    ap.add_argument("--kbt-seed", type=int, default=0, help="kbt's seed (runs 0..runs-1) [0]")
    ap.add_argument("--kbt-world", action="append", default=None,
                    help="kbt worlds to run: 'default' and/or a preset name (repeatable) [default, kilobox]")
    ap.add_argument("--no-kbt", action="store_true", help="run kilobox only")
    ap.add_argument("--work", type=Path, default=Path("/tmp/kilobox-build"), help="build directory")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)

    from kbt.io import read_tree
    from kbt.resources import resources

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    binary, world_file = build(args.checkout.resolve(), args.work, log)
    world_text = world_file.read_text()
    worlds = {} if args.no_kbt else kbt_worlds(args.kbt_world or ["default", "kilobox"])
    seeds = range(args.first_seed, args.first_seed + args.runs * args.seed_stride, args.seed_stride)
    report = {"kilobox": {"branch": BRANCH, "seeds": f"{seeds.start}, {seeds.start + seeds.step}, ..., "
                                                      f"{seeds[-1]}"},
              "kbt_seed": args.kbt_seed, "trees": {}}
    for path in args.trees:
        tree = read_tree(path)
        text = to_kilobox(tree)
        wpath = world_file.parent / f"kbt_{Path(path).stem}.world"
        wpath.write_text(world_with_tree(world_text, text))
        t0 = time.monotonic()
        foods = [run_kilobox(binary, wpath, s) for s in seeds]
        log(f"{path}: kilobox {args.runs} runs in {time.monotonic() - t0:.0f} s")
        from kbt.sim.world import World

        food_max = World().food_max
        entry = {"kilobox_tree": text, "k": resources(tree).k,
                 "kilobox": stats([f / food_max for f in foods]) | {"food": stats(foods)}}
        for name, w in worlds.items():
            from kbt.sim import simulate

            t0 = time.monotonic()
            res = simulate(tree, w, args.kbt_seed, range(args.runs))
            log(f"{path}: kbt --world {name} {args.runs} runs in {time.monotonic() - t0:.0f} s")
            foods_k = [r.food for r in res]
            s = stats([f / w.food_max for f in foods_k]) | {"food": stats(foods_k)}
            kb = entry["kilobox"]
            comb = math.hypot(kb["sem"], s["sem"])
            s["minus_kilobox"] = s["mean"] - kb["mean"]
            s["combined_sem"] = comb
            s["z"] = s["minus_kilobox"] / comb if comb else 0.0
            entry[f"kbt_{name}"] = s
        report["trees"][path] = entry
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        cols = ["kilobox"] + [f"kbt_{n}" for n in worlds]
        print(f"{'tree':32}" + "".join(f"{c:>26}" for c in cols))
        for path, e in report["trees"].items():
            cells = []
            for c in cols:
                s = e[c]
                z = f" z{s['z']:+.1f}" if "z" in s else ""
                cells.append(f"{s['mean']:.4f} sd {s['sd']:.4f}{z}")
            print(f"{path:32}" + "".join(f"{c:>26}" for c in cells))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(130)
    except (subprocess.CalledProcessError, OSError) as err:
        print(f"kilobox.py: {err}", file=sys.stderr)
        sys.exit(2)

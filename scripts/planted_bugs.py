#!/usr/bin/env python
"""Re-plant the bugs of issue 14 (and the hand-planted mutations of tests/MUTATIONS.md)
one at a time in a scratch copy of the checkout and check that the default suite's
tests catch each.

    python scripts/planted_bugs.py            # every bug, against the tests listed for it
    python scripts/planted_bugs.py 3 8        # only these
    python scripts/planted_bugs.py --suite 4  # against the whole default suite (-n 2; slow)
    python scripts/planted_bugs.py --list

The checkout itself is never modified: each bug is planted in a copy under a
temporary directory (the files `git ls-files` knows plus untracked test files),
so an interrupted run leaves nothing behind.  Exit 1 if any bug survives.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Bug:
    key: str
    what: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]  # pytest node ids (default suite) expected to fail


BUGS = (
    Bug("1", "simplify assumes received_signal/detected_food/carrying_food are 0/1 without --assume-ranges",
        "kbt/simplify/analysis.py",
        "if ranges and operand.index in ASSUMED_RANGES:",
        "if (ranges or operand.index in BINARY_SENSORS) and operand.index in ASSUMED_RANGES:",
        ("tests/test_simplify_props.py",)),
    Bug("2", "known_conditions keeps what is known past a child that can return RUNNING",
        "kbt/simplify/known_conditions.py",
        "        if info.can & R:\n            known.clear()",
        "        if info.can & R:\n            pass",
        ("tests/test_simplify_props.py",)),
    Bug("3", "bt_init accepts a left entry index equal to BT_ENTRIES (>= became >)",
        "kbt/runtime/bt.c",
        "(!(n[0] & BT_LEFT_CONST) && n[2] >= BT_ENTRIES)",
        "(!(n[0] & BT_LEFT_CONST) && n[2] > BT_ENTRIES)",
        ("tests/test_runtime.py::test_bt_init_boundary_fields",)),
    Bug("3b", "bt_init accepts a right entry index equal to BT_ENTRIES",
        "kbt/runtime/bt.c",
        "n[len - 1] >= BT_ENTRIES",
        "n[len - 1] > BT_ENTRIES",
        ("tests/test_runtime.py::test_bt_init_boundary_fields",)),
    Bug("4", "kbt size: a tree exactly at --max-usage is reported over (<= became <)",
        "kbt/size.py",
        "return self.resources.r_usage <= self.max_usage",
        "return self.resources.r_usage < self.max_usage",
        ("tests/test_size.py",)),
    Bug("5", "the parser accepts composites of 64 children",
        "kbt/parse.py",
        "if not 2 <= n <= MAX_ARITY:",
        "if not 2 <= n <= MAX_ARITY + 1:",
        ("tests/test_language.py",)),
    Bug("6", "kbt evolve writes the checkpoint first instead of last",
        "kbt/evolve/run.py",
        "        write_atomic(self.out / HISTORY, self.history_csv())\n",
        "        write_atomic(self.out / CHECKPOINT, json.dumps(self.checkpoint(), indent=1) + \"\\n\")\n"
        "        write_atomic(self.out / HISTORY, self.history_csv())\n",
        ("tests/test_evolve_loop.py",)),
    Bug("7", "evolve's evaluation tasks simulate runs start+1..stop",
        "kbt/evolve/evaluate.py",
        "simulate(_tree(text), _world(world_json), seed, range(start, stop))",
        "simulate(_tree(text), _world(world_json), seed, range(start + 1, stop + 1))",
        ("tests/test_evolve_loop.py::test_an_evaluation_task_is_the_simulators_fitness_of_exactly_its_runs",
         "tests/test_evolve_cli.py::test_evolve_fitness_is_the_simulators")),
    Bug("8", "the food-distance sensor's sign is flipped (the default engine, C)",
        "kbt/sim/csim/ksim.c",
        "bb[8] = (float)(af - rb->avg_f);",
        "bb[8] = (float)(rb->avg_f - af);",
        ("tests/test_sim_properties.py",)),
    Bug("8b", "the nest-distance sensor's sign is flipped (the default engine, C)",
        "kbt/sim/csim/ksim.c",
        "bb[9] = (float)(an - rb->avg_n);",
        "bb[9] = (float)(rb->avg_n - an);",
        ("tests/test_sim_properties.py",)),
    Bug("8p", "the food-distance sensor's sign is flipped (the pymunk reference engine)",
        "kbt/sim/_kernels.py",
        "bb[r, 8] = np.float32(af - fst[F_AVG_F, r])",
        "bb[r, 8] = np.float32(fst[F_AVG_F, r] - af)",
        ("tests/test_sim_properties.py",)),
    Bug("8bp", "the nest-distance sensor's sign is flipped (the pymunk reference engine)",
        "kbt/sim/_kernels.py",
        "bb[r, 9] = np.float32(an - fst[F_AVG_N, r])",
        "bb[r, 9] = np.float32(fst[F_AVG_N, r] - an)",
        ("tests/test_sim_properties.py",)),
    # Hand-planted mutations where mutmut cannot reach (tests/MUTATIONS.md):
    # the C runtime, and the simulator at the level of its public behaviour.
    Bug("C1", "bt.c probm: a draw equal to a cumulative sum picks that child (> became >=)",
        "kbt/runtime/bt.c", "        if (acc > r) {", "        if (acc >= r) {",
        ("tests/test_runtime.py::test_runtime_ties_and_probm_edges",)),
    Bug("C2", "bt.c seqm/selm: a stopping child does not reset the resume index",
        "kbt/runtime/bt.c", "                if (s == stop) {\n                    j = 0;",
        "                if (s == stop) {\n                    j = j;",
        ("tests/test_runtime.py::test_runtime_matches_reference_on_random_trees",)),
    Bug("C3", "bt.c repeat: a failing child keeps the repeat's count",
        "kbt/runtime/bt.c", "        if (s == BT_FAILURE) {\n            n[3] = 0;",
        "        if (s == BT_FAILURE) {\n            n[3] = n[3];",
        ("tests/test_runtime.py::test_runtime_matches_reference_on_random_trees",)),
    Bug("C4", "bt.c ifge compares with > instead of >=",
        "kbt/runtime/bt.c", "return x >= y ? BT_SUCCESS : BT_FAILURE;", "return x > y ? BT_SUCCESS : BT_FAILURE;",
        ("tests/test_runtime.py::test_runtime_ties_and_probm_edges",)),
    Bug("C5", "bt.c grows a static byte of RAM (the README's 6 bytes)",
        "kbt/runtime/bt.c", "static bt_draw_fn bt_draw;", "static bt_draw_fn bt_draw;\nvolatile uint8_t bt_spare;",
        ("tests/test_runtime.py::test_runtime_footprint_on_the_kilobot",)),
    Bug("C6", "bt_init accepts a set of entry 3 (received_signal)",
        "kbt/runtime/bt.c", "if (n[2] != BT_SCRATCHPAD && n[2] != BT_SEND_SIGNAL) {",
        "if (n[2] != BT_SCRATCHPAD && n[2] != BT_SEND_SIGNAL && n[2] != 3) {",
        ("tests/test_runtime.py::test_bt_init_boundary_fields",)),
    Bug("S1", "sim: the food-distance delta is halved (its sign, all Fig 5 reads, is kept; C engine)",
        "kbt/sim/csim/ksim.c", "bb[8] = (float)(af - rb->avg_f);", "bb[8] = (float)(0.5 * (af - rb->avg_f));",
        ("tests/test_sim_properties.py",)),
    Bug("S1p", "sim: the food-distance delta is halved (pymunk reference engine)",
        "kbt/sim/_kernels.py", "bb[r, 8] = np.float32(af - fst[F_AVG_F, r])",
        "bb[r, 8] = np.float32(0.5 * (af - fst[F_AVG_F, r]))",
        ("tests/test_sim_properties.py",)),
    Bug("P1", "a broken pipe is no longer caught (kbt fmt x | head)",
        "kbt/cli/__init__.py",
        "        except BrokenPipeError:\n",
        "        except ZeroDivisionError:\n",
        ("tests/test_cli_lang.py::test_output_to_a_closed_pipe_is_not_an_error",)),
    Bug("R1", "krng Lemire: the rejection threshold one below (2^32 - range) mod range",
        "kbt/sim/csim/krng.c",
        "(uint32_t)(0xFFFFFFFFu - (uint32_t)rng) % excl",
        "((uint32_t)(0xFFFFFFFFu - (uint32_t)rng) % excl - 1u)",
        ("tests/test_crng.py::test_lemire_at_its_rejection_threshold",)),
    Bug("R2", "krng next32: no buffering of the upper half",
        "kbt/sim/csim/krng.c",
        "if (g->has32) {",
        "if (0) {",
        ("tests/test_crng.py::test_the_core_stream_is_numpys_draw_for_draw",)),
    Bug("R3", "krng ziggurat: ki_d[9] one more (a draw on the strip's edge takes the fast path)",
        "kbt/sim/csim/kzig.h",
        "0x000F4F469561255Cu,",
        "0x000F4F469561255Du,",
        ("tests/test_crng.py::test_double_normals_at_every_strips_boundary_equal_numpys",)),
    Bug("R4", "krng ziggurat: fi_d[30] one ulp up",
        "kbt/sim/csim/kzig.h",
        "0x1.729e5f43f6d12p-1,",
        "0x1.729e5f43f6d13p-1,",
        ("tests/test_crng.py::test_double_wedges_at_their_accept_edge_equal_numpys",)),
    Bug("R5", "ksim_run_seeded: the kilobox clocks drawn before the noise",
        "kbt/sim/csim/ksim.c",
        "clock[2 * i] = 1.0 + krng_normal(&ahead) * P[P_CLOCK_SD];",
        "clock[2 * i] = 1.0 + krng_normal(&g) * P[P_CLOCK_SD];",
        ("tests/test_crng.py::test_runs_drawn_in_the_core_equal_runs_fed_numpys_draws",)),
    Bug("E1", "evolve's savings-key cache keyed by the first 14 characters of the text",
        "kbt/evolve/savings.py", "    key = _KEYS.get(text, _MISSING)",
        "    text = text[:14]\n    key = _KEYS.get(text, _MISSING)",
        ("tests/test_evolve_speedups.py",)),
    Bug("E2", "evolve joins an evaluation's two halves in the wrong order",
        "kbt/evolve/run.py", "runs[key].extend(part)", "runs[key][:0] = part",
        ("tests/test_evolve_speedups.py",)),
    Bug("E3", "evolve skips rewriting a file it has written before, whatever the new content",
        "kbt/evolve/run.py", "if self._written.get(name) == text and path.exists():",
        "if name in self._written and path.exists():",
        ("tests/test_evolve_speedups.py",)),
    Bug("E4", "evolve cuts evaluations at run 5 whatever the simulator's units",
        "kbt/evolve/run.py", "self._cut = min(cuts, key=lambda c: abs(2 * c - sims)) if cuts else 0",
        "self._cut = 5 if sims > 5 else 0",
        ("tests/test_evolve_speedups.py",)),
    Bug("E5", "evolve breeds from the process-wide random (drawing_from rebinds nothing)",
        "kbt/evolve/streams.py", "    for m in modules:\n        m.random = rng", "    for m in modules:\n        pass",
        ("tests/test_evolve_streams.py",)),
    Bug("E6", "evolve's tournaments draw from the process-wide random (deap.tools.selection not rebound)",
        "kbt/evolve/streams.py", "return (gp, selection, pset, operators)", "return (gp, pset, operators)",
        ("tests/test_evolve_streams.py",)),
    Bug("E7", "evolve's new trees and constants draw from the process-wide random (kbt.evolve.pset not rebound)",
        "kbt/evolve/streams.py", "return (gp, selection, pset, operators)", "return (gp, selection, operators)",
        ("tests/test_evolve_streams.py",)),
    Bug("9", "per-run randomness seeded with run % 10 (numpy's stream: the pymunk engine, native.run_fed)",
        "kbt/sim/engine.py",
        "np.random.SeedSequence([seed, run])",
        "np.random.SeedSequence([seed, run % 10])",
        ("tests/test_crng.py::test_runs_drawn_in_the_core_equal_runs_fed_numpys_draws",)),
    Bug("9k", "per-run randomness seeded with run % 10 (the C core's stream, kbt's engine)",
        "kbt/sim/native.py",
        "for v in (int(seed), int(run_index)):",
        "for v in (int(seed), int(run_index) % 10):",
        ("tests/test_sim_properties.py",)),
)


def files_to_copy() -> list[str]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


def plant(bug: Bug, dest: Path) -> None:
    target = dest / bug.path
    text = target.read_text()
    if text.count(bug.old) != 1:
        raise SystemExit(f"bug {bug.key}: {bug.path} holds {text.count(bug.old)} copies of the text to "
                         "replace (the code moved: update scripts/planted_bugs.py)")
    target.write_text(text.replace(bug.old, bug.new))


def check(bug: Bug, suite: bool, verbose: bool) -> tuple[bool, float, str]:
    with tempfile.TemporaryDirectory(prefix=f"kbt-bug{bug.key}-") as tmp:
        dest = Path(tmp)
        for f in files_to_copy():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dest / f)
        plant(bug, dest)
        env = {**os.environ, "PYTHONPATH": str(dest), "NUMBA_CACHE_DIR": str(dest / ".numba"),
               "KBT_CACHE_DIR": str(dest / ".kbt-cache")}  # compiled engines: built from the planted source
        args = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "--no-header"]
        # the whole suite as the README runs it, on 2 workers (-x stops both at the first failure);
        # a bug's few listed tests in this process, where starting two workers would cost more
        args += ["-n", "2"] if suite else list(bug.tests)
        t0 = time.perf_counter()
        proc = subprocess.run(args, cwd=dest, env=env, capture_output=True, text=True, check=False)
        took = time.perf_counter() - t0
        failed = [line for line in proc.stdout.splitlines() if line.startswith(("FAILED", "ERROR"))]
        if verbose:
            print(proc.stdout[-3000:])
        # (pytest-xdist ends a -x run at its first failure with exit code 2, "Interrupted: stopping after")
        stopped = suite and proc.returncode == 2 and "stopping after 1 failures" in proc.stdout
        caught = (proc.returncode == 1 or stopped) and bool(failed)
        return caught, took, failed[0] if failed else proc.stdout[-300:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("keys", nargs="*", help="bugs to plant (default: all)")
    ap.add_argument("--suite", action="store_true", help="run the whole default suite (-n 2), not the listed tests")
    ap.add_argument("--tests", nargs="+", help="run these tests instead of the listed ones")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    bugs = [b for b in BUGS if not a.keys or b.key in a.keys]
    if a.tests:
        bugs = [Bug(b.key, b.what, b.path, b.old, b.new, tuple(a.tests)) for b in bugs]
    if a.list:
        for b in bugs:
            print(f"{b.key:>3}  {b.path:34} {b.what}")
        return 0
    survived = 0
    for b in bugs:
        caught, took, line = check(b, a.suite, a.verbose)
        survived += not caught
        print(f"bug {b.key:>3} {'caught  ' if caught else 'SURVIVED'} ({took:5.1f} s) {b.what}\n"
              f"          {line}", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())

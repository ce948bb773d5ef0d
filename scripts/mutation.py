#!/usr/bin/env python
"""Mutation testing of kbt's pure-Python core with mutmut, one module at a time.

    python scripts/mutation.py size resources          # these modules
    python scripts/mutation.py --all                   # every module in MODULES
    python scripts/mutation.py --list
    scripts/mutation.sh size parse                     # the same, niced, bounded, in the background

Each module runs in its own scratch copy of the checkout (under
$KBT_MUTATION_DIR, default /tmp/kbt-mutation/<module>), whose pyproject's
[tool.mutmut] is narrowed to that module and its fast tests (MODULES below),
so runs of different modules never share state and the checkout is never
touched.  mutmut keeps its results in the copy, so a second run of the same
module continues where the first stopped.  `--budget SECONDS` bounds each
module's mutmut run (what was tested by then is reported).  The summary line
per module gives killed / tested, the survivors and the untested ones;
`mutmut show NAME` in the copy shows a survivor's diff.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# module: (files mutmut may mutate, the tests that must kill their mutants).
# The selections are the fast tests that exercise the module directly; mutmut
# further runs only the selected tests that reach the mutated function.
MODULES: dict[str, tuple[list[str], list[str]]] = {
    "interp": (["kbt/interp.py"], ["tests/test_interp.py", "tests/test_simplify_paper.py"]),
    # parse, encode: test_parse_messages.py / test_encode_layout.py hold shorter versions of the
    # random round trips deselected here, and every parse message in-process (test_cli_lang.py's
    # subprocess runs cost two minutes per surviving mutant on the shared machine)
    "parse": (["kbt/parse.py"], ["tests/test_parse_messages.py", "tests/test_language.py", "tests/test_parse_cache.py",
                               "--deselect", "tests/test_language.py::test_parse_of_format_is_identity_and_format_is_idempotent",
                               "--deselect", "tests/test_language.py::test_both_styles_describe_the_same_tree"]),
    "format": (["kbt/format.py"], ["tests/test_language.py", "tests/test_cli_lang.py"]),
    "size": (["kbt/size.py"], ["tests/test_size.py"]),
    "resources": (["kbt/resources.py"], ["tests/test_size.py"]),
    "encode": (["kbt/encode.py"], ["tests/test_encode_layout.py", "tests/test_compile.py",
                                 "--deselect", "tests/test_compile.py::test_decode_encode_round_trip_on_random_trees"]),
    # (the property tests of test_simplify_props.py take minutes per mutant here, and
    # the golden pairs' and example trees' 20-30 traces seconds: test_simplify_analysis.py
    # has a quick fixed sample of the same guarantee, and oracles for the analysis)
    "simplify": (["kbt/simplify/*"], [
        "tests/test_simplify_analysis.py", "tests/test_simplify_explain.py", "tests/test_simplify_edges.py",
        "tests/test_simplify_rules.py::test_golden",
        "tests/test_simplify_rules.py::test_every_rule_has_golden_cases_including_one_it_leaves_alone",
        "tests/test_simplify_paper.py::test_fig5_has_the_papers_three_clauses",
        "tests/test_simplify_paper.py::test_fig5_keeps_the_second_check_the_hand_version_dropped_and_needs_it",
        "tests/test_simplify_paper.py::test_fig5_explain_names_lines_and_reasons",
        "tests/test_simplify_props.py::test_probm_tags_survive_so_draws_stay_per_node",
        "tests/test_simplify_props.py::test_untagged_probms_get_the_interpreters_preorder_keys"]),
    # (test_evolve_fast.py: tiny runs checked against independent recomputations, a few
    # seconds per mutant; test_evolve_loop.py's longer runs would take ~20 s per survivor)
    "evolve_run": (["kbt/evolve/run.py"], ["tests/test_evolve_fast.py", "tests/test_evolve_fast_edges.py",
                                           "tests/test_evolve_speedups.py"]),
    # (the subprocess tests of test_evolve_cli.py run mutants too, but mutmut
    # cannot see which functions a subprocess reached: in-process tests only;
    # test_evolve_evaluators.py drives real worker processes and an in-process Dask cluster)
    "evolve_evaluate": (["kbt/evolve/evaluate.py"], ["tests/test_evolve_evaluators.py",
                                                     "tests/test_evolve_fast.py"]),
    # start-up: kbt's own table (rich is the oracle), the tree cache, kbt sim's statistics (numpy the oracle);
    # in-process tests only (the subprocess ones cannot be seen reaching a function)
    "table": (["kbt/cli/table.py"], ["tests/test_cli_table.py",
                                     "--deselect", "tests/test_cli_table.py::test_kbt_sim_prints_rich_s_table",
                                     "--deselect", "tests/test_cli_table.py::test_a_file_name_is_printed_as_it_is_not_read_as_markup"]),
    "treecache": (["kbt/treecache.py"], [
        "tests/test_tree_cache.py", "--deselect", "tests/test_tree_cache.py::test_concurrent_processes_share_entries_safely",
        "tests/test_parse_messages.py::test_the_grammar_comes_from_the_package_when_installed_else_from_the_source_tree"]),
    "sim_report": (["kbt/sim/report.py"], ["tests/test_sim_summary.py"]),
}


# Extra [tool.mutmut] settings per module.  Dask's workers, forked from mutmut's main process
# after it has run the Dask tests once, hang until mutmut's CPU-time limit: a fork server.
EXTRA_CONFIG: dict[str, str] = {"evolve_evaluate": 'process_isolation = "forkserver"'}


def files_to_copy() -> list[str]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


def narrowed_config(text: str, only: list[str], tests: list[str], extra: str = "") -> str:
    """The pyproject text with [tool.mutmut]'s only_mutate and test selection replaced (and `extra` added)."""
    def toml_list(items: list[str]) -> str:
        return "[" + ", ".join(json.dumps(i) for i in items) + "]"

    text = re.sub(r"(?ms)^only_mutate = \[.*?\]\n",
                  lambda _: f"only_mutate = {toml_list(only)}\n" + (extra + "\n" if extra else ""), text)
    return re.sub(r"(?ms)^pytest_add_cli_args_test_selection = \[.*?\]\n",
                  f"pytest_add_cli_args_test_selection = {toml_list(tests)}\n", text)


def prepare(module: str, base: Path) -> Path:
    only, tests = MODULES[module]
    dest = base / module
    dest.mkdir(parents=True, exist_ok=True)
    for f in files_to_copy():
        src, dst = ROOT / f, dest / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        if not dst.exists() or dst.read_bytes() != src.read_bytes():
            shutil.copy2(src, dst)
    pyproject = dest / "pyproject.toml"
    pyproject.write_text(narrowed_config((ROOT / "pyproject.toml").read_text(), only, tests,
                                         EXTRA_CONFIG.get(module, "")))
    return dest


def results(dest: Path) -> dict[str, str]:
    proc = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=dest,
                          capture_output=True, text=True, check=False)
    out = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"\s*(\S+):\s*(\w[\w ]*)$", line)
        if m:
            out[m[1]] = m[2].strip()
    return out


def _mutmut_run(dest: Path, env: dict, budget: float, children: int) -> tuple[int | None, str]:
    proc = subprocess.Popen([sys.executable, "-m", "mutmut", "run", "--max-children", str(children)],
                            cwd=dest, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=max(budget, 1))
    except subprocess.TimeoutExpired:
        # Out of time: what was tested so far is in mutmut's results.  (Not a new
        # session: mutmut then stops before testing anything.)
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    return proc.returncode, err or ""


def run_module(module: str, base: Path, budget: float, children: int) -> dict:
    dest = prepare(module, base)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(dest / "mutants")  # the mutated copy, never /work/main's install
    t0 = time.monotonic()
    # A first run in a fresh copy (mutmut 3.10) sometimes generates the mutants and
    # collects the stats but tests nothing: run again while time is left.
    for _ in range(3):
        code, err = _mutmut_run(dest, env, budget - (time.monotonic() - t0), children)
        status = results(dest)
        if "not checked" not in status.values() or time.monotonic() - t0 > budget - 5:
            break
    took = time.monotonic() - t0
    counts: dict[str, int] = {}
    for s in status.values():
        counts[s] = counts.get(s, 0) + 1
    killed = counts.get("killed", 0) + counts.get("timeout", 0)
    # A mutant no selected test reaches ("no tests") survives too: it counts against the rate.
    tested = killed + counts.get("survived", 0) + counts.get("suspicious", 0) + counts.get("no tests", 0)
    return {"module": module, "seconds": round(took), "killed": killed, "tested": tested,
            "rate": round(100 * killed / tested, 1) if tested else None, "counts": counts,
            "survived": sorted(k for k, s in status.items() if s in ("survived", "suspicious", "no tests")),
            "copy": str(dest), "returncode": code,
            "stderr": err[-2000:] if code not in (0, None) or not tested else ""}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="*")
    ap.add_argument("--all", action="store_true")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--budget", type=float, default=1800, help="seconds per module (default 1800)")
    ap.add_argument("--children", type=int, default=1, help="mutmut worker processes (default 1)")
    ap.add_argument("--dir", default=os.environ.get("KBT_MUTATION_DIR", "/tmp/kbt-mutation"))
    ap.add_argument("--json", help="append each module's summary to this JSON-lines file")
    a = ap.parse_args()
    if a.list:
        for m, (only, tests) in MODULES.items():
            print(f"{m:16} {' '.join(only):28} {' '.join(tests)}")
        return 0
    mods = list(MODULES) if a.all else a.modules
    unknown = [m for m in mods if m not in MODULES]
    if unknown or not mods:
        ap.error(f"modules: {' '.join(MODULES)} (unknown: {' '.join(unknown)})")
    for m in mods:
        r = run_module(m, Path(a.dir), a.budget, a.children)
        print(f"{m}: killed {r['killed']} of {r['tested']} tested ({r['rate']}%), {r['counts']}, "
              f"{r['seconds']} s; copy {r['copy']}", flush=True)
        for name in r["survived"]:
            print(f"  survived: {name}")
        if r["stderr"]:
            print(f"  mutmut: {r['stderr']}")
        if a.json:
            with open(a.json, "a") as fh:
                fh.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

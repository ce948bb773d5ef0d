"""The README says every command it shows works: its code blocks, run.

Every shell command in a README code block (fenced ``sh`` blocks, indented
blocks, `$ ` prompts, YAML `run:` steps) must be classified in COMMANDS below:
run as shown, run with small options substituted (fewer generations, runs,
shorter simulations, one process: what the README's own timings say is long), or skipped
with the reason.  A command added to the README without a row here fails
`test_every_readme_command_is_classified`.  The runnable ones run in order in a
scratch directory (with the checkout's trees/ and benchmarks/ linked in), as
`python -m kbt` of this checkout; shown output (the `$ kbt simplify
--explain` example) must appear.  The TOML example must load as a world.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from kbt.sim import World

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
SHELL_START = ("kbt ", "python ", "pip ", "apt-get ", "dask ", "scripts/")

# Small options: a short world simulated in batches of 2 runs (small.toml, written
# into the scratch directory), two generations of five.  One process each: the
# worker paths have their own tests (test_evolve_cli.py, test_sim_cli.py), except
# for one `kbt sim --workers 2` here.
SMALL_WORLD = "test_length = 20\nbatch = 2\n"
SMALL_EVOLVE = "--generations 2 --population 5 --final-runs 2 --sims 2 --world small.toml"
SKIP, AS_IS = "skip", "as is"

COMMANDS: dict[str, tuple[str, str]] = {
    # command as in the README: (what the test runs or SKIP/AS_IS, why)
    "pip install . && kbt evolve -o runs/quick --generations 10 --workers 2": (
        SKIP, "pip install is the suite's precondition; the same kbt evolve runs from 'Evolving'"),
    "apt-get update -qq && apt-get install -y -qq gcc make gcc-avr avr-libc binutils-avr >/dev/null && "
    "python -m pip install -q '.[test]' && python -m pytest -n 2": (
        SKIP, "installs system packages and runs this very suite"),
    "kbt sim TREE|- [--runs 200] [--seed 0] [--workers 1] [--world FILE.toml|PRESET ...] [--json] "
    "[--trails FILE.png|.svg] [--record FILE.npz] [--controller model|firmware]": (SKIP, "a synopsis"),
    "kbt report runs/25": (AS_IS, "the small runs/25 above"),
    "kbt report runs/25 --markdown --top 5": (AS_IS, ""),
    "kbt report --reevaluate runs/old --workers 2": (SKIP, "needs a run directory of an older kbt (runs/old)"),
    "python benchmarks/strategies.py --out runs/pilot2 --world benchmarks/worlds/small.toml \\": (
        SKIP, "a benchmark of evolution strategies: hours"),
    "python benchmarks/strategies.py --out runs/pilot4 --test-length 120 --lineages 8 \\": (
        SKIP, "a benchmark of evolution strategies: hours"),
    "kbt sim trees/paper_fig5.bt --controller firmware": (
        "kbt sim trees/paper_fig5.bt --controller firmware --runs 2 --world small.toml",
        "200 runs of the compiled firmware: 2 short ones"),
    "kbt firmware TREE|- -o DIR [--classifier dlp|ambient] [--force] [--allow-over-budget] [--json] "
    "[--no-size]": (SKIP, "a synopsis"),
    "kbt convert FILE|- --to btcpp|json|bt [--from btcpp|json|bt] [-o FILE]": (SKIP, "a synopsis"),
    "kbt convert trees/paper_fig5.bt --to btcpp -o fig5.xml": (AS_IS, ""),
    "kbt convert fig5.xml --to bt": (AS_IS, "reads the file the command above wrote"),
    "kbt convert trees/random_walk.bt --to json | kbt convert - --to bt": (AS_IS, ""),
    "kbt trace TREE|- (--inputs FILE.csv|- | --run R [--robot K] [--world FILE.toml]) [--seed 0] "
    "[--ticks START:END] [--json] [--btlog FILE.btlog]": (SKIP, "a synopsis"),
    "kbt trace trees/paper_fig5.bt --inputs docs/trace_inputs.csv --ticks 1": (AS_IS, ""),
    "kbt sim TREE --coverage [--json] [--runs N] ...": (SKIP, "a synopsis"),
    "kbt sim TREE --runs 1 --animate run0.gif|run0.mp4 [--fps 10] [--speed SECONDS_PER_SECOND]": (
        SKIP, "a synopsis"),
    "kbt sim trees/paper_fig5.bt --runs 200 --workers 2": (
        "kbt sim trees/paper_fig5.bt --runs 4 --workers 2 --world small.toml",
        "200 runs take a minute: 4 short ones in 2 batches, one per worker"),
    "kbt sim trees/forward.bt --runs 10 --json": (AS_IS, ""),
    "kbt sim trees/paper_fig5.bt --runs 1 --trails fig4.png": (AS_IS, ""),
    "kbt simplify trees/paper_fig5.bt | kbt sim - --runs 20": (AS_IS, ""),
    "kbt evolve [-o RUN_DIR] [--generations 200] [--population 25] [--seed S] [--workers N] "
    "[--scheduler ADDRESS] [--lineages K] [--final-runs 200] [--resume RUN_DIR] "
    "[--world FILE.toml] [--sims 10] [--test-length 300] [--elite 3] [--tournament 3] "
    "[--crossover 0.8] [--mut-subtree 0.05] [--mut-shrink 0.1] [--mut-node 0.5] "
    "[--mut-ephemeral 0.5] [--max-depth 31] [--strategy paper|noise|islands] [--migration-interval 5] "
    "[--migrants 1] [--no-savings] [--max-simulations N] [--quiet] [--json]": (SKIP, "a synopsis, not a command"),
    "kbt evolve -o runs/quick --generations 10 --workers 2": (
        f"kbt evolve -o runs/quick2 {SMALL_EVOLVE}", "30 s: small options"),
    "kbt evolve -o runs/paper --workers 2": (
        f"kbt evolve -o runs/paper {SMALL_EVOLVE}", "11 minutes: small options"),
    "kbt evolve -o runs/25 --lineages 25 --workers 2": (
        f"kbt evolve -o runs/25 --lineages 2 {SMALL_EVOLVE}", "hours: small options, 2 lineages"),
    "kbt evolve --resume runs/paper": (AS_IS, "resumes the (finished) small run above"),
    "kbt plot runs/25 -o fig3.png": (AS_IS, ""),
    "dask scheduler": (SKIP, "starts a cluster; tests/test_evolve_cli.py runs a real one"),
    "dask worker tcp://HOST:8786 --nworkers auto --nthreads 1": (SKIP, "needs a cluster (see above)"),
    "kbt evolve --scheduler tcp://HOST:8786 --lineages 25 -o runs/25": (
        SKIP, "needs a cluster at HOST; tests/test_evolve_cli.py runs the same against a real one"),
    "kbt size --max-usage 0.75 trees/*.bt": (AS_IS, "the CI step"),
    "kbt simplify --explain trees/paper_fig5.bt > /dev/null": (AS_IS, "its shown output is checked"),
    "python scripts/planted_bugs.py": (SKIP, "minutes: a test run per planted bug (see tests/MUTATIONS.md)"),
    "python tests/test_sim_paper.py --write-golden": (SKIP, "rewrites a golden file of the checkout"),
    "scripts/mutation.sh size parse": (SKIP, "a background job of many minutes"),
    "kbt simplify FILE|- [-o OUT] [--explain] [--assume-ranges] [--compact] [--json]": (
        SKIP, "a synopsis, not a command"),
}


def code_blocks(text: str) -> list[tuple[str, list[str]]]:
    """(language, lines) of every fenced and every indented code block."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            lang, body, i = line[3:].strip(), [], i + 1
            while not lines[i].startswith("```"):
                body.append(lines[i])
                i += 1
            blocks.append((lang, body))
        elif line.startswith("    ") and (i == 0 or not lines[i - 1].strip()):
            body = []
            while i < len(lines) and (lines[i].startswith("    ") or not lines[i].strip()):
                body.append(lines[i][4:])
                i += 1
            blocks.append(("indented", body))
            continue
        i += 1
    return blocks


def _join_continuations(body: list[str]) -> list[str]:
    """A synopsis continued on indented lines is one command."""
    out: list[str] = []
    for line in body:
        if out and line.startswith(" ") and out[-1].lstrip("$ ").startswith(SHELL_START) and "[" in out[-1]:
            out[-1] = out[-1] + " " + line.strip()
        else:
            out.append(line)
    return out


def readme_commands() -> list[str]:
    found = []
    for lang, body in code_blocks(README):
        if lang == "yaml":
            found += [m[1].strip() for line in body if (m := re.match(r"\s*(?:- )?run:\s*(.+)", line))]
            continue
        if lang not in ("sh", "bash", "indented", ""):
            continue
        for line in _join_continuations(body):
            cmd = line.strip()
            cmd = cmd.removeprefix("$ ")
            if not cmd.startswith(SHELL_START):
                continue
            cmd = re.sub(r"\s+#.*$", "", cmd)  # a trailing comment
            found.append(re.sub(r"\s+", " ", cmd))
    return found


def test_every_readme_command_is_classified():
    found = readme_commands()
    assert len(found) >= 15, found  # the extraction works
    missing = [c for c in found if c not in COMMANDS]
    assert not missing, f"README commands without a row in tests/test_readme.py COMMANDS: {missing}"
    stale = [c for c in COMMANDS if c not in found]
    assert not stale, f"rows for commands the README no longer shows: {stale}"
    for cmd, (run, why) in COMMANDS.items():
        assert run in (SKIP, AS_IS) or why, f"{cmd}: a substitution says why"


def _shell(cmd: str) -> str:
    """The command with every `kbt` (and `python`) being this checkout's."""
    py = sys.executable
    cmd = re.sub(r"(^|\|\s*|&&\s*)kbt ", rf"\1{py} -m kbt ", cmd)
    return re.sub(r"(^|\|\s*|&&\s*)python ", rf"\1{py} ", cmd)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("readme")
    for name in ("trees", "benchmarks", "docs"):
        (d / name).symlink_to(ROOT / name)
    (d / "small.toml").write_text(SMALL_WORLD)
    return d


def _run(cmd: str, cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(_shell(cmd), shell=True, cwd=cwd, env=ENV, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, f"README command `{cmd}` exited {proc.returncode}:\n{proc.stderr[-2000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def test_readme_commands_run(scratch):
    ran = 0
    for cmd in readme_commands():
        run, _ = COMMANDS[cmd]
        if run == SKIP:
            continue
        proc = _run(cmd if run == AS_IS else run, scratch)
        ran += 1
        if cmd.startswith("kbt simplify --explain"):
            _check_shown_output(cmd, proc.stderr)
    assert ran >= 10
    assert (scratch / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (scratch / "fig3.png").stat().st_size > 1000
    for run_dir in ("quick2", "paper", "25"):
        assert (scratch / "runs" / run_dir / "best.bt").exists(), run_dir


def _check_shown_output(cmd: str, stderr: str) -> None:
    """The lines the README shows below `$ cmd`, except `...`, appear in that order."""
    block = next(body for _, body in code_blocks(README) if any(cmd in line for line in body))
    shown = [line.strip() for line in block if line.strip() and not line.strip().startswith("$")]
    shown = [line for line in shown if line != "..."]
    assert len(shown) >= 3
    got = [line.strip() for line in stderr.splitlines()]
    at = 0
    for line in shown:
        norm = re.sub(r"\s+", " ", line)
        hits = [i for i in range(at, len(got)) if re.sub(r"\s+", " ", got[i]) == norm]
        assert hits, f"the README shows `{line}` for `{cmd}`; it printed:\n{stderr}"
        at = hits[0] + 1


def test_readme_world_example_loads(tmp_path):
    (toml,) = [body for lang, body in code_blocks(README) if lang == "toml"]
    path = tmp_path / "world.toml"
    path.write_text("\n".join(toml) + "\n")
    w = World.load(path)
    assert w.test_length == 60 and w.reception_prob == 1.0


def test_ci_runs_exactly_the_readmes_test_command():
    """.ci/run's command is the README's second block (the install and the parallel suite), character for
    character: what CI times is what the README tells a contributor to run."""
    (ci,) = [line for line in (ROOT / ".ci" / "run").read_text().splitlines()
             if line.strip() and not line.startswith(("#", "set ", "cd ", "export "))]
    _, second = [body for lang, body in code_blocks(README) if lang == "sh"][:2]
    assert [ci] == second
    assert ci.endswith("python -m pytest -n 2")  # in parallel here, never in addopts (mutmut runs pytest itself)
    import shlex
    import tomllib

    addopts = shlex.split(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["addopts"])
    assert not [a for a in addopts if a.startswith(("-n", "--numprocesses", "--dist"))], addopts

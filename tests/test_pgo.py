"""The simulator core's profile-guided build (kbt/sim/native.py, `_build`).

With GCC the core is compiled instrumented, trained on a short workload in a
child process, and compiled again with the profile; anything that goes wrong
on the way gives the plain build.  Each test builds a core in a fresh cache
through a logging wrapper around the real compiler, and checks which builds
ran and that the core it left simulates exactly what this process's core does
(tests/test_csim_layout.py holds the default core to plain reference builds
bit for bit).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys

import pytest

from kbt.io import read_tree
from kbt.sim import World, native, simulate

REAL_CC = native._find_compiler()
pytestmark = pytest.mark.skipif(REAL_CC is None or not native._pgo_wanted(REAL_CC),
                                reason="needs GCC (the profile-guided build is GCC's)")

# The wrapper logs each command line, one per line; MODE says what it does to them.
WRAPPER = r"""#!/bin/sh
echo "$*" >> "$LOG"
case " $* " in
  *" -fprofile-generate "*)
    case "$MODE" in
      fail) echo "cc: error: no profiling here" >&2; exit 1 ;;
      blind)  # an instrumented build without instrumentation: its training writes no profile
        args=""
        for a in "$@"; do
          case "$a" in -fprofile-*) ;; *) args="$args '$a'" ;; esac
        done
        eval exec "$REAL" $args ;;
    esac ;;
esac
exec "$REAL" "$@"
"""

PROBE = ("import os; from kbt.sim import World, native, simulate; from kbt.io import read_tree; "
         "print(os.path.basename(native._library_path())); "
         "print([r.fitness for r in simulate(read_tree('trees/paper_fig5.bt'), World(test_length=20.0), 3, [0, 1])])")


def build(tmp_path, mode: str = "", pgo: str | None = None) -> tuple[str, list[list[str]], list[str]]:
    """A core built in a fresh cache by a child process: its name, the compiler's command lines, the
    cache's entries (after the child ran a simulation with it)."""
    cc = tmp_path / "gcc-logging"
    cc.write_text(WRAPPER)
    cc.chmod(0o755)
    cache, log = tmp_path / "cache", tmp_path / "cc.log"
    env = {**os.environ, "CC": str(cc), "REAL": REAL_CC, "LOG": str(log), "MODE": mode,
           "KBT_CACHE_DIR": str(cache), "PYTHONPATH": os.pathsep.join(sys.path)}
    env.pop("KBT_PGO", None)
    if pgo is not None:
        env["KBT_PGO"] = pgo
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=300,
                       check=False)
    assert r.returncode == 0, r.stderr
    name, fitness = r.stdout.split("\n")[:2]
    want = [x.fitness for x in simulate(read_tree("trees/paper_fig5.bt"), World(test_length=20.0), 3, [0, 1])]
    assert fitness == str(want)  # the same results as this process's core, bit for bit (repr of floats)
    lines = [shlex.split(x) for x in log.read_text().splitlines()]
    return name, lines, sorted(os.listdir(cache))


def kind(cmd: list[str]) -> str:
    if "-fprofile-generate" in cmd:
        return "instrumented"
    if "-fprofile-use" in cmd:
        return "guided"
    return "plain"


def test_with_gcc_the_core_is_built_instrumented_trained_and_built_again_with_its_profile(tmp_path):
    name, cmds, entries = build(tmp_path)
    assert [kind(c) for c in cmds] == ["instrumented", "guided"]
    # both stages write the same file in one private folder: GCC finds the profile by that name
    (out1,), (out2,) = [[c[i + 1] for i, a in enumerate(c) if a == "-o"] for c in cmds]
    assert out1 == out2 and os.path.basename(os.path.dirname(out1)).startswith(".ksim-pgo-")
    assert all(f"-fprofile-dir={os.path.dirname(out1)}" in c for c in cmds)
    assert name in entries and not [e for e in entries if e.startswith(".")]  # no build folder left behind


def test_a_failed_instrumented_build_gives_the_plain_core(tmp_path):
    name, cmds, entries = build(tmp_path, mode="fail")
    assert [kind(c) for c in cmds] == ["instrumented", "plain"]
    assert name in entries and not [e for e in entries if e.startswith(".")]


def test_a_training_that_leaves_no_profile_gives_the_plain_core(tmp_path):
    name, cmds, entries = build(tmp_path, mode="blind")
    assert [kind(c) for c in cmds] == ["instrumented", "plain"]
    assert name in entries and not [e for e in entries if e.startswith(".")]


def test_kbt_pgo_0_builds_the_plain_core_once_under_another_name(tmp_path):
    name, cmds, _ = build(tmp_path, pgo="0")
    assert [kind(c) for c in cmds] == ["plain"]
    assert name != os.path.basename(native._library_path())  # the guided core's entry is another one


def test_only_gcc_gets_the_guided_build(monkeypatch):
    monkeypatch.delenv("KBT_PGO", raising=False)
    assert native._pgo_wanted("/usr/bin/x86_64-linux-gnu-gcc-12")
    assert not native._pgo_wanted("/usr/bin/clang-16")
    assert not native._pgo_wanted("/usr/bin/cc-wrapper")
    assert not native._pgo_wanted(None)
    monkeypatch.setenv("KBT_PGO", "0")
    assert not native._pgo_wanted("/usr/bin/gcc")

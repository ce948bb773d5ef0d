"""The installed package finds its grammar (and other data) without the source tree."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_carries_the_grammar_and_the_installed_package_uses_it(tmp_path):
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
         str(tmp_path / "dist"), str(ROOT)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("kbt-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "site")
    assert {"kbt/grammars/kbt.lark", "kbt/runtime/bt.c", "kbt/runtime/bt.h",
            "kbt/sim/csim/ksim.c", "kbt/sim/csim/ksim.h"} <= names  # the sim core is built from these
    assert (tmp_path / "site/kbt/grammars/kbt.lark").read_text() == (ROOT / "grammars/kbt.lark").read_text()
    # Run from an empty folder with only the unpacked wheel on the path.
    probe = (
        "import kbt.parse as p, pathlib; "
        "print(p.grammar_path()); "
        "print(p.parse_tree('seqm2(mf(), ml())'))"
    )
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=tmp_path,
                         env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin"}, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    grammar, tree = run.stdout.splitlines()
    assert Path(grammar).resolve() == (tmp_path / "site/kbt/grammars/kbt.lark").resolve()
    assert tree.startswith("Seq(")

"""kbt simplify through the real command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from kbt.comments import split_header, with_header
from kbt.format import format_tree
from kbt.io import read_tree
from kbt.simplify import simplify

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"


def kbt(*args: str, stdin: str | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "kbt", *args], check=False, input=stdin, capture_output=True,
                          text=True, env=env, cwd=cwd or ROOT, timeout=120)


def test_prints_canonical_form_and_explains_on_stderr():
    res = kbt("simplify", "--explain", str(FIG5))
    assert res.returncode == 0, res.stderr
    header = split_header(FIG5.read_text())[0]  # the header is kept, as kbt fmt keeps it
    assert res.stdout == with_header(header, format_tree(simplify(read_tree(str(FIG5)))))
    err = res.stderr.splitlines()
    assert err[0] == ("line 5: send_signal is never written (always 0.0), so "
                      "ifgevar(send_signal, detected_food) is ifge(0.0, detected_food)")
    assert err[-2:] == ["before: 24 nodes, 119 bytes, depth 6", "after:  19 nodes, 105 bytes, depth 4"]
    # Without --explain, stderr stays quiet.
    assert kbt("simplify", str(FIG5)).stderr == ""


def test_composes_in_a_pipeline_and_writes_output_atomically(tmp_path):
    first = kbt("simplify", "-", stdin=FIG5.read_text())
    again = kbt("simplify", "-", stdin=first.stdout)
    fmt = kbt("fmt", "--check", "-", stdin=first.stdout)
    assert first.returncode == again.returncode == fmt.returncode == 0
    assert again.stdout == first.stdout  # idempotent through text too
    out = tmp_path / "small.bt"
    res = kbt("simplify", str(FIG5), "-o", str(out))
    assert res.returncode == 0 and res.stdout == ""
    assert out.read_text() == first.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["small.bt"]  # no temporary left behind


def test_assume_ranges_states_its_assumptions():
    tree = "seqm3(ifgecon(detected_food, -0.5), ifltcon(density, 0), mf())\n"
    plain = kbt("simplify", "--compact", "-", stdin=tree)
    assert plain.stdout == "seqm3(ifgecon(detected_food, -0.5), ifltcon(density, 0.0), mf())\n"
    res = kbt("simplify", "--compact", "--assume-ranges", "--explain", "-", stdin=tree)
    assert res.stdout == "failurel()\n"
    assert "line 1: assuming detected_food is 0 or 1 (--assume-ranges), ifgecon(detected_food, -0.5) " \
           "always succeeds: successl()" in res.stderr
    assert "assuming density >= 0 (--assume-ranges)" in res.stderr
    assert "assumed (--assume-ranges): density >= 0" in res.stderr


def test_json_output():
    res = kbt("simplify", "--json", str(FIG5))
    data = json.loads(res.stdout)
    assert data["tree"] == format_tree(simplify(read_tree(str(FIG5))))
    assert data["before"] == {"nodes": 24, "bytes": 119, "depth": 6}
    assert data["after"] == {"nodes": 19, "bytes": 105, "depth": 4}
    first = data["rewrites"][0]
    assert (first["line"], first["column"], first["rule"]) == (5, 9, "constant_entries")


def test_bad_input_is_one_located_error_and_exit_2(tmp_path):
    bad = tmp_path / "bad.bt"
    bad.write_text("seqm2(\n    mf(),\n    ifgevar(motors, density))\n")
    res = kbt("simplify", str(bad))
    assert res.returncode == 2
    assert res.stderr.startswith(f"{bad}:3:13: entry 0 cannot be read")
    assert "Traceback" not in res.stderr
    res = kbt("simplify", str(tmp_path / "missing.bt"))
    assert res.returncode == 2 and "no such file" in res.stderr and "Traceback" not in res.stderr

"""Every command under hostile streams, paths and option values (issue 13: C7, U1, L3, L4, U8, W1, W2, C6).

The classes: every command's standard output to a full disk or a closed
stream, and standard input closed, is one line and exit 2; every output
path (into a directory, a missing folder, over a read-only file, through a
link) is handled the same way by every command, before any long work; no
float option takes nan or inf; a C name that kbt accepts compiles.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"
FORWARD = ROOT / "trees" / "forward.bt"


def kbt(*args, stdin=None, stdout=subprocess.PIPE, close=(), cwd=None, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def closer():
        for fd in close:
            os.close(fd)

    return subprocess.run([sys.executable, "-m", "kbt", *map(str, args)], check=False, input=stdin, stdout=stdout,
                          stderr=subprocess.PIPE, text=True, env=env, cwd=cwd, timeout=timeout,
                          preexec_fn=closer if close else None)


def _one_line_exit_2(res, *words):
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for w in words:
        assert w in lines[0], res.stderr


@pytest.fixture(scope="module")
def short_world(tmp_path_factory):
    p = tmp_path_factory.mktemp("w") / "w.toml"
    p.write_text("test_length = 10\nbatch = 1\n")
    return p


STDOUT_COMMANDS = [["fmt", FORWARD], ["size", FORWARD], ["size", "--json", FORWARD], ["simplify", FIG5],
                   ["simplify", "--json", FIG5], ["show", FORWARD], ["show", "--dot", FORWARD], ["compile", FORWARD],
                   ["sim", FORWARD, "--runs", "1", "--world", "WORLD", "--json"],
                   ["sim", FORWARD, "--runs", "1", "--world", "WORLD"], ["--help"], ["--version"], ["fmt", "--help"],
                   ["convert", FORWARD, "--to", "json"], ["convert", FORWARD, "--to", "btcpp"],
                   ["trace", FORWARD, "--run", "0", "--world", "WORLD", "--json"],
                   ["trace", FORWARD, "--run", "0", "--world", "WORLD"]]


@pytest.mark.parametrize("cmd", STDOUT_COMMANDS, ids=lambda c: " ".join(map(str, c[:2])).replace(str(ROOT), ""))
def test_stdout_on_a_full_disk_is_one_line_and_exit_2_for_every_command(short_world, cmd):
    with open("/dev/full", "w") as full:
        res = kbt(*[short_world if c == "WORLD" else c for c in cmd], stdout=full)
    _one_line_exit_2(res, "standard output", "No space left on device")


@pytest.mark.parametrize("cmd", STDOUT_COMMANDS, ids=lambda c: " ".join(map(str, c[:2])).replace(str(ROOT), ""))
def test_a_closed_stdout_is_one_line_and_exit_2_for_every_command(short_world, cmd):
    res = kbt(*[short_world if c == "WORLD" else c for c in cmd], close=(1,))
    _one_line_exit_2(res, "standard output is closed")


@pytest.mark.parametrize("cmd", [["fmt", "-"], ["size", "-"], ["simplify", "-"], ["show", "-"], ["compile", "-"],
                                 ["fmt", "--check", "-"]])
def test_a_closed_stdin_is_one_line_and_exit_2(cmd):
    res = kbt(*cmd, close=(0,))
    _one_line_exit_2(res, "standard input is closed")


def test_a_reader_that_goes_away_is_not_an_error():
    p = subprocess.Popen([sys.executable, "-m", "kbt", "show", "--dot", str(FIG5)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    p.stdout.close()
    with p.stderr:
        err = p.stderr.read()
    assert p.wait(60) == 0
    assert b"Traceback" not in err


# ---------------------------------------------------------------------------------------------------------
# Output paths: one table, every command that writes a file.

def _writers(out: Path, world: Path, evrun: Path) -> list[list]:
    return [["simplify", FIG5, "-o", out], ["compile", FIG5, "-o", out],
            ["sim", FORWARD, "--runs", "1", "--world", world, "--record", out],
            ["sim", FORWARD, "--runs", "1", "--world", world, "--trails", out],
            ["plot", evrun, "-o", out], ["convert", FIG5, "--to", "json", "-o", out],
            ["trace", FORWARD, "--run", "0", "--world", world, "--btlog", out],
            ["sim", FORWARD, "--runs", "1", "--world", world, "--animate", out]]


@pytest.fixture(scope="module")
def evrun(tmp_path_factory):
    d = tmp_path_factory.mktemp("run") / "run"
    d.mkdir()
    (d / "history.csv").write_text("lineage,generation,max,mean\n0,0,0.01,0.005\n0,1,0.02,0.01\n")
    (d / "final.json").write_text(json.dumps({"fitness": [0.01, 0.02, 0.03]}))
    return d


def _suffix(cmd: list) -> str:
    if "--trails" in cmd:
        return ".png"
    if "--animate" in cmd:
        return ".gif"
    return {"simplify": ".bt", "compile": ".h", "plot": ".png", "convert": ".json", "trace": ".btlog"}.get(
        cmd[0], ".npz")


@pytest.mark.parametrize("case", ["directory", "missing folder", "read-only file"])
def test_every_output_path_is_refused_the_same_way(tmp_path, short_world, evrun, case):
    for i, cmd in enumerate(_writers(Path("X"), short_world, evrun)):
        target = tmp_path / f"out{i}{_suffix(cmd)}"
        if case == "directory":
            target.mkdir()
        elif case == "missing folder":
            target = tmp_path / "nowhere" / target.name
        else:
            target.write_text("keep\n")
            target.chmod(0o444)
        cmd = [target if c == Path("X") else c for c in cmd]
        res = kbt(*cmd)
        _one_line_exit_2(res, str(target))
        assert ("is a directory" if case == "directory" else "cannot write") in res.stderr
        if case == "read-only file":
            assert target.read_text() == "keep\n"
        assert not [p for p in tmp_path.rglob("*.tmp")], "a temporary file was left"


def test_outputs_are_checked_before_simulating(tmp_path, monkeypatch):
    # --record/--trails into a directory fail before the (long) simulation starts.
    from kbt.cli import main
    from kbt.sim import parallel

    called = []
    monkeypatch.setattr(parallel, "simulate_many", lambda *a, **k: called.append(1) or [])
    (tmp_path / "d.png").mkdir()
    for opt in ("--record", "--trails"):
        res = CliRunner().invoke(main, ["sim", str(FIG5), "--runs", "60", opt, str(tmp_path / "d.png")])
        assert res.exit_code == 2 and "is a directory" in res.output
    assert not called


def test_outputs_are_written_through_a_symbolic_link_keeping_it(tmp_path, short_world, evrun):
    for i, cmd in enumerate(_writers(Path("X"), short_world, evrun)):
        suffix = _suffix(cmd)
        target, link = tmp_path / f"t{i}{suffix}", tmp_path / f"l{i}{suffix}"
        target.write_text("old\n")
        target.chmod(0o640)
        link.symlink_to(target.name)
        res = kbt(*[link if c == Path("X") else c for c in cmd])
        assert res.returncode == 0, res.stderr
        assert link.is_symlink() and target.read_bytes() != b"old\n"
        assert stat.S_IMODE(target.stat().st_mode) == 0o640  # the mode is kept


# ---------------------------------------------------------------------------------------------------------
# fmt --write, fmt --check, simplify -o


def test_fmt_write_through_links_keeps_mode_and_refuses_read_only_and_hard_links(tmp_path):
    ugly = "seqm2( mf(), ml())\n"
    target, link = tmp_path / "target.bt", tmp_path / "link.bt"
    target.write_text(ugly)
    target.chmod(0o600)
    link.symlink_to("target.bt")
    assert kbt("fmt", "--write", link).returncode == 0
    assert link.is_symlink() and target.read_text() == "seqm2(\n    mf(),\n    ml())\n"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    ro = tmp_path / "ro.bt"
    ro.write_text(ugly)
    ro.chmod(0o444)
    h1, h2 = tmp_path / "h1.bt", tmp_path / "h2.bt"
    h1.write_text(ugly)
    os.link(h1, h2)
    res = kbt("fmt", "--write", ro, h1)
    assert res.returncode == 2
    assert f"{ro}: cannot write: the file is read-only" in res.stderr
    assert f"{h1}: cannot write: the file has 2 hard links" in res.stderr
    assert ro.read_text() == ugly and h1.read_text() == ugly and os.stat(h1).st_nlink == 2


def test_fmt_check_and_write_report_every_file(tmp_path):
    good, ugly, bad, missing = (tmp_path / n for n in ("good.bt", "ugly.bt", "bad.bt", "missing.bt"))
    good.write_text("mf()\n")
    ugly.write_text("mf( )\n")
    bad.write_text("bogus(\n")
    res = kbt("fmt", "--check", bad, ugly, missing, good)
    assert res.returncode == 2  # a file could not be read or parsed
    assert "bad.bt:1:7" in res.stderr and "ugly.bt: not in canonical form" in res.stderr
    assert "missing.bt: no such file" in res.stderr
    assert kbt("fmt", "--check", ugly, good).returncode == 1
    res = kbt("fmt", "--write", bad, ugly)
    assert res.returncode == 2 and "bad.bt:1:7" in res.stderr and ugly.read_text() == "mf()\n"


def test_simplify_keeps_the_header_onto_its_own_input(tmp_path):
    p = tmp_path / "best.bt"
    shutil.copy(FIG5, p)
    header = [ln for ln in FIG5.read_text().splitlines() if ln.startswith("#")]
    assert header
    assert kbt("simplify", p, "-o", p).returncode == 0
    assert p.read_text().splitlines()[: len(header)] == header
    assert kbt("simplify", p).stdout.splitlines()[: len(header)] == header
    assert kbt("fmt", "--check", p).returncode == 0


# ---------------------------------------------------------------------------------------------------------
# compile --name


BAD_NAMES = ["uint8_t", "UINT8_MAX", "INT_LEAST16_MIN", "SIZE_MAX", "uintptr_t", "_Static_assert", "_Atomic",
             "_Pragma", "_stdint", "__x", "_x", "foo\n", "foo\nbar", "int", "static", "bool", "true", "typeof",
             "1abc", "a-b", "", "é", "bt_init", "kbt_bt", "a" * 80, "x_t", "INTMAX_C"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_compile_refuses_names_that_break_the_header(name):
    from kbt.compile import check_name
    from kbt.errors import UsageError

    with pytest.raises(UsageError, match="--name"):
        check_name(name)


_ident = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,60}", fullmatch=True) | st.sampled_from(
    ["uint8", "UINT8", "INT8", "size", "SIZE", "bt_tree", "main", "tree_t0", "int8_x", "stdint", "STDINT"])


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@settings(max_examples=40, deadline=None)
@given(_ident)
def test_every_name_compile_accepts_compiles_with_gcc(tmp_path_factory, name):
    from kbt.compile import c_header, check_name, write_runtime
    from kbt.errors import UsageError
    from kbt.io import read_tree

    try:
        check_name(name)
    except UsageError:
        return
    d = tmp_path_factory.mktemp("c")
    write_runtime(d)
    (d / "name.h").write_text(c_header(read_tree(str(FIG5)), "fig5", name))
    (d / "name.c").write_text(f'#include "bt.h"\n#include "name.h"\nunsigned use(void) '
                              f'{{ return (unsigned)sizeof {name} + {name.upper()}_SIZE + {name.upper()}_DEPTH; }}\n')
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", "name.c", "-o",
                          "name.o"], check=False, cwd=d, capture_output=True, text=True)
    assert res.returncode == 0, (name, res.stderr)


# ---------------------------------------------------------------------------------------------------------
# Float options: no command takes nan or inf.


def _all_commands():
    from kbt.cli import COMMANDS, main

    ctx = click.Context(main)
    return {name: main.get_command(ctx, name) for name in COMMANDS}


def test_every_float_option_refuses_nan_and_inf():
    from kbt.cli.common import FiniteFloat

    found = 0
    for name, cmd in _all_commands().items():
        if cmd is None:
            continue
        for p in cmd.params:
            if isinstance(p.type, click.types.FloatParamType):
                found += 1
                assert isinstance(p.type, FiniteFloat), f"kbt {name} {p.opts[0]}"
                for bad in ("nan", "inf", "-inf", "1e999", "NaN"):
                    with pytest.raises(click.BadParameter):
                        p.type.convert(bad, p, None)
    assert found >= 1


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_size_max_usage_must_be_finite(value):
    res = kbt("size", FIG5, "--max-usage", value)
    assert res.returncode == 2 and "--max-usage" in res.stderr and "Traceback" not in res.stderr


def test_json_output_is_strict_json():
    from kbt.cli.common import json_safe

    data = {"a": float("nan"), "b": [float("inf"), 1.5, {"c": float("-inf")}], "d": "x"}
    text = json.dumps(json_safe(data), allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [None, 1.5, {"c": None}], "d": "x"}


# ---------------------------------------------------------------------------------------------------------
# kbt plot


def test_plot_hostile_run_directories_are_one_line_errors(tmp_path, evrun):
    runs = {}
    for case in ("nan", "inf", "final_dir", "final_nan", "final_binary"):
        d = tmp_path / case
        shutil.copytree(evrun, d)
        runs[case] = d
    (runs["nan"] / "history.csv").write_text("lineage,generation,max,mean\n0,0,nan,0\n")
    (runs["inf"] / "history.csv").write_text("lineage,generation,max,mean\n0,0,0.1,0\n0,1,inf,0\n")
    (runs["final_dir"] / "final.json").unlink()
    (runs["final_dir"] / "final.json").mkdir()
    (runs["final_nan"] / "final.json").write_text('{"fitness": [0.1, NaN]}')
    (runs["final_binary"] / "final.json").write_bytes(b"\xff\xfe\x00")
    for case, d in runs.items():
        res = kbt("plot", d, "-o", tmp_path / f"{case}.png")
        _one_line_exit_2(res)
        assert not (tmp_path / f"{case}.png").exists()


@pytest.mark.parametrize("text", ["$\\frac{$", "$x^$", "a $b$ c", "$$", "\\$"])
def test_plot_shows_titles_and_run_names_as_written(tmp_path, evrun, text):
    d = tmp_path / f"run {text}"
    shutil.copytree(evrun, d)
    out = tmp_path / "p.svg"
    res = kbt("plot", d, "--title", text, "-o", out)
    assert res.returncode == 0, res.stderr

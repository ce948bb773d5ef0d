"""`kbt sim` without click (kbt.cli.simrun.fast_arguments): the same arguments, outputs and exit codes as click's.

The fast path takes only command lines it reads itself and leaves the rest to click; these tests hold
its reading to click's (in process, on many generated command lines) and its whole processes to the
click command's (stdout, stderr and exit code, subprocess against subprocess).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys

import click
import pytest

from kbt.cli import simrun
from kbt.cli.sim import sim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _click_params(args: list[str]) -> dict | None:
    """The parameters click gives the command for `kbt sim ARGS`, or None if click refuses them."""
    try:
        with sim.make_context("sim", list(args)) as ctx:
            return dict(ctx.params)
    except (click.exceptions.Exit, click.UsageError, click.BadParameter):
        return None


def test_the_option_table_is_the_click_commands():
    params = {p.name: p for p in sim.params}
    for option, (name, kind) in simrun.FAST_OPTIONS.items():
        p = params[name]
        assert p.opts == [option] and not p.secondary_opts, option
        if kind == "flag":
            assert p.is_flag and not p.multiple, option
        elif kind == "multiple":
            assert p.multiple and p.type is click.STRING and not p.is_flag, option
        else:
            assert isinstance(p.type, click.IntRange) and not p.multiple and not p.is_flag, option
            assert (p.type.min, p.type.max, p.type.min_open, p.type.clamp) == (kind, None, False, False), option
    (file,) = [p for p in sim.params if isinstance(p, click.Argument)]
    assert file.name == "file" and file.required and file.nargs == 1 and file.type is click.STRING
    # every parameter's default, as click resolves it
    assert simrun.DEFAULTS | {"file": "t.bt"} == _click_params(["t.bt"])
    assert set(simrun.DEFAULTS) | {"file"} == set(params)


WORDS = ["t.bt", "-", "x", "trees/a b.bt", "", "-x", "--", "-h", "--help", "--runs", "--runs=3", "--runs=", "--seed",
         "--seed=0", "--workers", "--workers=2", "--world", "--world=kilobox", "--json", "--json=1", "--jso",
         "--fps", "--coverage", "--controller", "--Runs", "3", "0", "1", "007", "-1", "+2", " 2", "2 ", "1.5", "1e3",
         "1_0", "\u0662", "99999999999999999999", "18446744073709551616", "kilobox", "w.toml", "\x1b[31m",
         "sim", "--trails", "out.png"]


def _argvs(n: int, seed: int) -> list[list[str]]:
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        out.append(["sim", *(rng.choice(WORDS) for _ in range(rng.randint(0, 6)))])
    return out


@pytest.mark.parametrize("seed", range(4))
def test_what_the_fast_path_takes_click_reads_the_same(seed):
    taken = 0
    for argv in _argvs(1500, seed):
        fast = simrun.fast_arguments(argv)
        if fast is None:
            continue
        taken += 1
        assert _click_params(argv[1:]) == fast, argv
    assert taken > 50  # (the generator reaches the fast path)


@pytest.mark.parametrize("argv", [
    ["sim", "t.bt"], ["sim", "-"], ["sim", "t.bt", "--runs", "3", "--seed=5", "--workers", "2", "--json"],
    ["sim", "--world", "kilobox", "t.bt", "--world=w.toml"], ["sim", "t.bt", "--runs", "007"],
], ids=str)
def test_plain_command_lines_take_the_fast_path(argv):
    assert simrun.fast_arguments(argv) is not None


@pytest.mark.parametrize("argv", [
    [], ["fmt", "t.bt"], ["sim"], ["sim", "-h"], ["sim", "t.bt", "--help"], ["sim", "t.bt", "u.bt"],
    ["sim", "t.bt", "--runs"], ["sim", "t.bt", "--runs", "0"], ["sim", "t.bt", "--runs", "1", "--runs", "2"],
    ["sim", "t.bt", "--seed", "-1"], ["sim", "t.bt", "--runs", "+2"], ["sim", "t.bt", "--runs", "1_0"],
    ["sim", "t.bt", "--runs", "\u0662"], ["sim", "t.bt", "--runs", "9" * 19], ["sim", "t.bt", "--json=1"],
    ["sim", "t.bt", "--fps", "5"], ["sim", "--", "t.bt"], ["sim", "t.bt", "--world", "-x"],
    ["sim", "\x1b[31mt.bt"], ["sim", ""], ["--version"],
], ids=str)
def test_everything_else_is_left_to_click(argv):
    assert simrun.fast_arguments(argv) is None


# --- whole processes: `python -m kbt` (the fast path where it applies) against the click command alone

CLICK_ONLY = ("import runpy, kbt.cli.simrun as s; s.fast_arguments = lambda argv: None; "
              "runpy.run_module('kbt', run_name='__main__', alter_sys=True)")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("fast")
    (d / "t.bt").write_text((__import__("pathlib").Path(ROOT) / "trees" / "paper_fig5.bt").read_text())
    (d / "p.bt").write_text("probm2(0.3, mf(), seqm2(ml(), ifge(detected_food, 0.5)))\n")
    (d / "bad.bt").write_text("seqm2(mf(),\n  nosuch())\n")
    (d / "bin.bt").write_bytes(b"mf(\xff)\n")
    (d / "short.toml").write_text("test_length = 10\n")
    (d / "kb.toml").write_text('preset = "kilobox"\ntest_length = 5\n')
    (d / "unknown.toml").write_text("test_lenght = 10\n")
    (d / "bad.toml").write_text("test_length = = 3\n")
    (d / "esc.toml").write_text('"test\\u001b[31mlength" = 3\n')  # a key with a style code, in the message
    (d / "big.toml").write_text("test_length = 86400\nphysics_rate = 1000\ncontrol_rate = 1000\n")
    (d / "dir.bt").mkdir()
    return d


def _run(prefix: list[str], argv: list[str], folder, stdin: str) -> tuple[int, str, str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, *sys.path]), "KBT_CACHE_DIR": str(folder / "cache")}
    r = subprocess.run([sys.executable, *prefix, *argv], cwd=folder, input=stdin, capture_output=True, text=True,
                       env=env, timeout=300, check=False)
    return r.returncode, r.stdout, r.stderr


W = ["--world", "short.toml"]
CASES = [
    # simulated: the fast path's
    ["sim", "t.bt", "--runs", "2", *W], ["sim", "t.bt", "--runs", "1"], ["sim", "t.bt", "--runs=1", "--json"],
    ["sim", "p.bt", "--runs", "3", "--seed", "7", *W, "--json"], ["sim", "-", "--runs", "2", *W],
    ["sim", "t.bt", "--runs", "2", "--world", "kb.toml"],
    ["sim", "p.bt", "--runs", "1", "--world", "kilobox", "--world=short.toml"],
    ["sim", "t.bt", "--runs", "4", "--workers", "2", *W, "--json"],
    # refused by kbt on the fast path: files, trees, worlds, memory
    ["sim", "missing.bt"], ["sim", "dir.bt"], ["sim", "bad.bt", *W], ["sim", "bin.bt"],
    ["sim", "t.bt", "--world", "nosuch"], ["sim", "t.bt", "--world", "kilobx"],
    ["sim", "t.bt", "--world", "unknown.toml"], ["sim", "t.bt", "--world", "bad.toml"],
    ["sim", "t.bt", "--world", "esc.toml"], ["sim", "t.bt", "--world", "big.toml"],
    ["sim", "t.bt", "--runs", "1000000", *W, "--workers", "100000"],
    # left to click
    ["sim", ""], ["sim", "t.bt", "--runs", "0"], ["sim", "t.bt", "--runs", "x"], ["sim", "t.bt", "--runs", "1.5"],
    ["sim", "t.bt", "--seed", "-3"], ["sim", "t.bt", "--runs"], ["sim", "t.bt", "u.bt"], ["sim"], ["sim", "--help"],
    ["sim", "t.bt", "--runs", "1", "--unknown"], ["sim", "\x1b[31mmissing.bt"],
    ["sim", "t.bt", "--seed", "18446744073709551616", "--runs", "1", *W],
    ["sim", "t.bt", "--runs", "99999999999", "--world", "big.toml"],
    ["sim", "t.bt", "--json", "--runs", "1", "--runs", "2", *W],
]


@pytest.mark.parametrize("argv", CASES, ids=[" ".join(c)[:60] for c in CASES])
def test_the_fast_path_prints_and_exits_as_the_click_command(argv, folder):
    stdin = "seqm2(mf(), ml())\n"
    fast = _run(["-m", "kbt"], argv, folder, stdin)
    slow = _run(["-c", CLICK_ONLY], argv, folder, stdin)
    assert fast == slow
    assert fast[0] != 0 or fast[1]  # (something was simulated, or refused)


class _Left(Exception):
    """os._exit, in a test: the process would have ended here."""


def _leave(code):
    raise _Left(code)


def test_the_teardown_is_skipped_only_when_nothing_is_left_to_tear_down(monkeypatch):
    import threading

    monkeypatch.setattr(os, "_exit", _leave)
    for name in ("multiprocessing", "concurrent.futures"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.setattr(threading, "active_count", lambda: 1)  # (the test runner may have threads of its own)
    with pytest.raises(_Left) as left:  # nothing else: leaves at once
        simrun._exit_done()
    assert left.value.args == (0,)
    for name in ("multiprocessing", "concurrent.futures"):  # a worker pool was loaded: the full exit
        monkeypatch.setitem(sys.modules, name, sys)
        with pytest.raises(SystemExit) as e:
            simrun._exit_done()
        assert e.value.code == 0
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(threading, "active_count", lambda: 2)  # another thread: the full exit (which joins it)
    with pytest.raises(SystemExit):
        simrun._exit_done()


@pytest.mark.parametrize("message", ["plain", "", "\x1b[31mred\x1b[0m text", "a\x1b[1;2mb", "lone \x1b escape",
                                     "\x1b[", "x\x1b[?25ly", "\x1b]8;;link\x1b\\", "é \x1b[4mü\x1b[24m"])
@pytest.mark.parametrize("tty", [False, True])
def test_say_writes_what_click_echo_writes(monkeypatch, message, tty):
    # kbt.cli.process.say is click.echo(err=True) without click: styles removed off a terminal
    import io

    import click

    from kbt.cli.process import say

    class Stream(io.StringIO):
        def isatty(self):
            return tty

    outs = []
    for write in (say, lambda m: click.echo(m, err=True)):
        stream = Stream()
        monkeypatch.setattr(sys, "stderr", stream)
        write(message)
        outs.append(stream.getvalue())
    assert outs[0] == outs[1]

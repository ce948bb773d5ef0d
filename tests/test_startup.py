"""Commands that do not simulate import none of the simulator's heavy dependencies (start-up time)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("numba", "pymunk", "dask", "distributed", "scipy")
PROBE = """
import sys
from kbt.cli import main
sys.argv = ["kbt", *sys.argv[1:]]
try:
    main()
except SystemExit:
    pass
print("HEAVY", sorted(m for m in {heavy!r} if m in sys.modules))
"""


def _heavy_imports(args, heavy, tmp_path):
    """Run `kbt ARGS` under PROBE: its last line (which of `heavy` it imported) and its stderr's tail."""
    if args[0] == "compile":
        args = [*args, "-o", str(tmp_path / "bt_tree.h")]
    r = subprocess.run([sys.executable, "-c", PROBE.format(heavy=heavy), *args], capture_output=True, text=True,
                       timeout=120, check=False)
    return r.stdout.strip().splitlines()[-1], r.stderr[-500:]


@pytest.mark.parametrize("args", [
    ["fmt", "trees/paper_fig5.bt"],
    ["size", "trees/paper_fig5.bt"],
    ["simplify", "trees/paper_fig5.bt"],
    ["compile", "trees/paper_fig5.bt"],
    ["show", "trees/paper_fig5.bt"],
    ["--help"],
], ids=lambda a: a[0])
def test_non_simulating_commands_import_no_heavy_dependency(args, tmp_path):
    last, err = _heavy_imports(args, HEAVY, tmp_path)
    assert last == "HEAVY []", (last, err)


@pytest.mark.parametrize("args", [
    ["fmt", "trees/paper_fig5.bt"],
    ["size", "trees/paper_fig5.bt"],
    ["compile", "trees/paper_fig5.bt"],
    ["show", "trees/paper_fig5.bt"],
    ["--help"],
], ids=lambda a: a[0])
def test_commands_that_only_read_and_write_trees_do_not_import_numpy(args, tmp_path):
    # numpy's import is the largest part of a kbt process's start-up; `kbt size` runs in CI loops
    last, err = _heavy_imports(args, ("numpy",), tmp_path)
    assert last == "HEAVY []", (last, err)


@pytest.mark.parametrize("preset", [None, "3"])
def test_the_command_line_limits_openblas_to_one_thread_unless_the_user_chose(preset):
    # numpy's OpenBLAS starts one thread per core at import; kbt makes no BLAS calls.  (The
    # library leaves the environment alone: a program using both may want BLAS threads.)
    import os
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset:
        env["OPENBLAS_NUM_THREADS"] = preset
    probe = "import os, kbt.cli, numpy; print(os.environ['OPENBLAS_NUM_THREADS'])"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120, check=True)
    assert r.stdout.strip() == (preset or "1")


def test_kbt_help_lists_each_command_as_click_would_with_the_command_loaded():
    # `kbt --help` lists stand-ins made from kbt.cli.SUMMARIES (importing `sim` loads the simulator)
    import click

    from kbt.cli import COMMANDS, SUMMARIES, main

    ctx = click.Context(main)
    assert list(SUMMARIES) == list(COMMANDS)
    for name in COMMANDS:
        cmd = main.get_command(ctx, name)
        assert SUMMARIES[name] == cmd.help.partition("\n\n")[0], name
        assert not cmd.hidden and not cmd.deprecated and cmd.short_help is None  # (a stand-in has neither)
    for width in (30, 60, 80, 100, 200):
        ours, stock = click.HelpFormatter(width=width), click.HelpFormatter(width=width)
        main.format_commands(ctx, ours)
        click.Group.format_commands(main, ctx, stock)  # with the real commands (get_command, not listing)
        assert ours.getvalue() == stock.getvalue() and "sim " in ours.getvalue()


@pytest.fixture(scope="module")
def short_world(tmp_path_factory):
    p = tmp_path_factory.mktemp("world") / "short.toml"
    p.write_text("test_length = 10\n")
    return str(p)


def test_kbt_sim_of_a_tree_read_before_imports_neither_rich_nor_lark(short_world, tmp_path):
    # The table is kbt's own when stdout is not a terminal; the second read of a tree comes from
    # kbt's tree cache (kbt.treecache).  numpy is checked too once the simulator itself goes without it.
    r = subprocess.run([sys.executable, "-c", "import sys, kbt.sim.native; print('numpy' in sys.modules)"],
                       capture_output=True, text=True, timeout=120, check=True)
    heavy = ("rich", "lark", "kbt.parse", *(("numpy",) if r.stdout.split()[-1] == "False" else ()))
    args = ["sim", "trees/paper_fig5.bt", "--runs", "2", "--world", short_world]
    _heavy_imports(args, heavy, tmp_path)  # the first time: parsed, and cached
    from kbt import treecache

    entry = treecache.entry_path(Path("trees/paper_fig5.bt").read_bytes().decode("utf-8"))  # as kbt.io reads it
    if entry is None or not entry.exists():
        pytest.skip("kbt's cache directory is not writable here")
    for extra in ([], ["--json"]):
        last, err = _heavy_imports([*args, *extra], heavy, tmp_path)
        assert last == "HEAVY []", (extra, last, err)


def test_a_plain_kbt_sim_loads_no_click(short_world):
    # `python -m kbt sim FILE [plain options]` runs without click (kbt.cli.simrun); help and errors are click's.
    # Nor does it run inspect (with dis, ast, tokenize), which dataclasses imports: kbt.cli._defer_imports.
    probe = ("import runpy, sys\nsys.argv = ['kbt', *sys.argv[1:]]\nimport kbt.cli.simrun as s\n"
             "s._exit_done = lambda: sys.exit(0)  # (it would leave without the teardown, and this line)\n"
             "try:\n    runpy.run_module('kbt', run_name='__main__')\n"
             "except SystemExit as e:\n    code = e.code\nprint('CLICK', 'click' in sys.modules, 'dis' in sys.modules, code)")
    for args, want in ((["sim", "trees/paper_fig5.bt", "--runs", "2", "--world", short_world, "--json"], "False False 0"),
                       (["sim", "trees/paper_fig5.bt", "--world", "kilobox", "--world", short_world, "--runs", "1"],
                        "False False 0"),
                       (["sim", "trees/paper_fig5.bt", "--world", short_world, "--runs", "0"], "True True 2")):
        r = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, timeout=120,
                           check=False)
        assert r.stdout.strip().splitlines()[-1] == f"CLICK {want}", (args, r.stdout[-300:], r.stderr[-500:])


def test_a_deferred_inspect_is_the_real_one_when_used():
    probe = """
import sys, kbt.cli
kbt.cli._defer_imports()
import inspect, dataclasses
held, held_copy = inspect, sys.modules['copy']
assert 'dis' not in sys.modules and 'inspect' in sys.modules and 'weakref' not in sys.modules
@dataclasses.dataclass
class A:
    x: int
    y: str = 'a'
from inspect import signature
import inspect as again
print(A.__doc__, str(signature(A)), again is sys.modules['inspect'], held.getmodule(A) is sys.modules['__main__'],
      'dis' in sys.modules, held.signature is again.signature)
inner = [1, [2]]
out = dataclasses.asdict(A(inner))  # (deepcopy: copy's body runs now)
import copy
print(out == {'x': inner, 'y': 'a'}, out['x'] is not inner and out['x'][1] is not inner[1], 'weakref' in sys.modules,
      copy is sys.modules['copy'], held_copy.deepcopy is copy.deepcopy)
"""
    # under -S: no .pth file imports copy or weakref first (_bare_env)
    r = subprocess.run([sys.executable, "-S", "-c", probe], capture_output=True, text=True, env=_bare_env(),
                       timeout=120, check=True)
    assert r.stdout.split() == ["A(x:", "int,", "y:", "str", "=", "'a')", "(x:", "int,", "y:", "str", "=", "'a')",
                                "->", "None", "True", "True", "True", "True", "True", "True", "True", "True", "True"]


def _bare_env() -> dict[str, str]:
    """The environment for `python -S`: no site, so none of the interpreter's .pth files (a sandbox's
    certificate hook imports pathlib, tempfile, typing ...) imports anything first; kbt and its
    dependencies found by PYTHONPATH."""
    import os
    import site

    import kbt

    repo = str(Path(kbt.__file__).resolve().parent.parent)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([repo, *site.getsitepackages()])}


def test_a_plain_kbt_sim_from_warm_caches_loads_no_unpickler_encoder_or_presets(tmp_path):
    # the tree cache's entry holds the tree (marshal, not pickle) and its memory image (no kbt.encode);
    # the parameters each engine models are kbt.sim.world's (no presets: a dataclass and its worlds)
    probe = ("import runpy, sys\nsys.argv = ['kbt', *sys.argv[1:]]\nimport kbt.cli.simrun as s\n"
             "s._exit_done = lambda: sys.exit(0)\n"
             "try:\n    runpy.run_module('kbt', run_name='__main__')\n"
             "except SystemExit as e:\n    code = e.code\n"
             "print('LOADED', code, sorted(m for m in ('_pickle', 'pickle', 'kbt.encode', 'kbt.sim.presets', 'lark')"
             " if m in sys.modules))")
    import uuid

    tree = tmp_path / "t.bt"  # a text of its own (kbt's own cache: the core is built there once)
    tree.write_text(Path("trees/paper_fig5.bt").read_text() + f"# {uuid.uuid4()}\n")
    runs = [subprocess.run([sys.executable, "-c", probe, "sim", str(tree), "--runs", "1"], capture_output=True,
                           text=True, timeout=120, check=False) for _ in range(2)]
    from kbt import treecache

    entry = treecache.entry_path(tree.read_text())
    if entry is None or not entry.exists():
        pytest.skip("kbt's cache directory is not writable here")
    cold, warm = (r.stdout.strip().splitlines()[-1] for r in runs)
    assert "'lark'" in cold and cold.startswith("LOADED 0"), (cold, runs[0].stderr[-500:])  # parsed, then cached
    assert warm == "LOADED 0 []", (warm, runs[1].stderr[-500:])


# What a plain `kbt sim` of a cached tree must not import: each is a stdlib module the simulation does
# not use (pathlib with urllib.parse and ipaddress; tempfile with shutil, bz2, lzma and random;
# importlib.resources with zipfile; typing; importlib.util, contextlib and threading; weakref, which copy imports:
# dataclasses imports copy for deepcopy alone, and kbt.cli.DEFERRED leaves copy in sys.modules unrun until used),
# together a third of its start-up in a clean venv.
NOT_ON_THE_FAST_PATH = ("pathlib", "urllib.parse", "ipaddress", "fnmatch", "tempfile", "shutil", "bz2", "lzma",
                        "random", "importlib.resources", "importlib.readers", "zipfile", "typing", "hashlib",
                        "importlib.util", "contextlib", "threading", "weakref")
MODULES_PROBE = """
import os, sys
sys.argv = ["kbt", *sys.argv[1:]]
import kbt.cli.simrun as s

def done():  # where `kbt sim` leaves (os._exit): the modules it imported, on stderr's last line
    sys.stdout.flush()
    sys.stderr.write("MODULES " + " ".join(sorted(sys.modules)) + "\\n")
    sys.stderr.flush()
    os._exit(0)

s._exit_done = done
from kbt.cli import run
run()
"""


def _fast_path_modules(args) -> tuple[set[str], str]:
    """The modules a `kbt ARGS` run by kbt.cli.run imported, under `python -S` (_bare_env)."""
    r = subprocess.run([sys.executable, "-S", "-c", MODULES_PROBE, *args], capture_output=True, text=True,
                       env=_bare_env(), timeout=120, check=False)
    last = (r.stderr.strip().splitlines() or [""])[-1]
    if r.returncode != 0 or not last.startswith("MODULES "):
        return set(), f"exit {r.returncode}: {r.stderr[-800:]}"
    return set(last.split()[1:]), r.stdout


def test_a_plain_kbt_sim_imports_no_stdlib_module_it_does_not_use(short_world):
    args = ["sim", "trees/paper_fig5.bt", "--runs", "1"]
    _fast_path_modules(args)  # the first time: the tree parsed and cached (and the core built)
    from kbt import treecache

    entry = treecache.entry_path(Path("trees/paper_fig5.bt").read_bytes().decode("utf-8"))
    if entry is None or not entry.exists():
        pytest.skip("kbt's cache directory is not writable here")
    # (a world file is read by tomllib, which imports typing, which imports contextlib)
    for extra, allowed in (([], ()), (["--json"], ()), (["--world", short_world], ("typing", "contextlib"))):
        modules, out = _fast_path_modules([*args, *extra])
        assert {"kbt.sim.native", "kbt.treecache", "dataclasses"} <= modules, out  # (the probe saw the run)
        assert "fitness" in out  # (its table, or its JSON)
        assert sorted(modules & set(NOT_ON_THE_FAST_PATH) - set(allowed)) == [], extra


GC_PROBE = """
import gc, sys
sys.argv = ["kbt", *sys.argv[1:]]
import kbt.cli.simrun as s
seen = []

def done():
    print("GC", *seen, gc.isenabled())
    sys.exit(0)

s._exit_done = done
import kbt.cli as c
defer = c._defer_imports

def deferring():  # (kbt.sim.parallel imported after kbt's own deferrals, as in a real run)
    defer()
    import kbt.sim.parallel as par
    simulate = par.simulate_many
    def watched(*args, **kwargs):
        seen.extend([gc.isenabled(), gc.get_freeze_count() > 0])
        return simulate(*args, **kwargs)
    par.simulate_many = watched

c._defer_imports = deferring
c.run()
"""


def test_a_plain_kbt_sim_collects_garbage_while_it_simulates(short_world):
    # run_fast loads kbt without the cyclic collector; the simulation runs with it, the start-up's objects frozen
    for args, want in ((["sim", "trees/paper_fig5.bt", "--runs", "2", "--world", short_world], "GC True True True"),
                       (["sim", "trees/paper_fig5.bt", "--world", short_world, "--runs", "0"], "")):
        r = subprocess.run([sys.executable, "-c", GC_PROBE, *args], capture_output=True, text=True, timeout=120,
                           check=False)
        assert r.stdout.strip().splitlines()[-1:] == ([want] if want else []), (args, r.stdout[-300:], r.stderr[-300:])
        if not want:  # (click's path: refused, exit 2)
            assert r.returncode == 2

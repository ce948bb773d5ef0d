"""kbt.fastclass: dataclasses' classes, their generated methods compiled once and taken from a cache."""

from __future__ import annotations

import dataclasses
import marshal
import os
import subprocess
import sys
from pathlib import Path
from types import CodeType

import pytest

from kbt import fastclass

FINGERPRINT = r"""
import dataclasses, inspect, json, os, re, sys, types
import kbt.fastclass as fc
fc.SUPPORTED = {supported}
import kbt.errors, kbt.nodes, kbt.resources, kbt.sim, kbt.sim.presets, kbt.sim.engine, kbt.sim.world

def code(c):
    return [c.co_code.hex(), [code(k) if isinstance(k, types.CodeType) else repr(k) for k in c.co_consts],
            c.co_names, c.co_varnames, c.co_freevars, c.co_cellvars, c.co_argcount, c.co_kwonlyargcount,
            c.co_flags, c.co_qualname, c.co_filename]

def cell(v):
    return [code(v.__code__), v.__qualname__] if isinstance(v, types.FunctionType) else repr(v)

def cls(k):
    out = {{"params": repr(k.__dataclass_params__), "fields": repr(dataclasses.fields(k)),
           "slots": repr(getattr(k, "__slots__", None)), "match": repr(getattr(k, "__match_args__", None)),
           "doc": k.__doc__, "signature": str(inspect.signature(k)), "mro": repr(k.__mro__)}}
    for name, f in sorted(vars(k).items()):
        if isinstance(f, types.FunctionType):
            out[name] = [code(f.__code__), f.__qualname__, repr(f.__annotations__), repr(f.__defaults__),
                         repr(f.__kwdefaults__), [cell(c.cell_contents) for c in f.__closure__ or ()]]
        elif name == "__hash__":
            out[name] = repr(f)
    return out

found = {{}}
for m in [m for m in sys.modules if m.startswith("kbt.")]:
    for k in vars(sys.modules[m]).values():
        if isinstance(k, type) and dataclasses.is_dataclass(k) and k.__module__ == m:
            found[f"{{m}}.{{k.__qualname__}}"] = cls(k)
print(re.sub(r" at 0x[0-9a-f]+", "", json.dumps(found, sort_keys=True)))  # (addresses differ)
"""


def _fingerprint(supported: bool, cache_dir) -> dict:
    import json

    env = {**os.environ, "KBT_CACHE_DIR": str(cache_dir)}
    r = subprocess.run([sys.executable, "-c", FINGERPRINT.format(supported=supported)], capture_output=True,
                       text=True, env=env, timeout=120, check=True)
    return json.loads(r.stdout)


def test_kbts_dataclasses_are_exactly_those_dataclasses_makes(tmp_path):
    plain = _fingerprint(False, tmp_path / "plain")
    cold = _fingerprint(True, tmp_path / "cache")  # every text compiled, then stored
    assert list((tmp_path / "cache").glob("dataclasses-*.marshal"))
    warm = _fingerprint(True, tmp_path / "cache")  # every text from the cache
    assert {"kbt.nodes.Seq", "kbt.nodes.Prob", "kbt.sim.world.World", "kbt.sim.engine.RunResult",
            "kbt.errors.Problem", "kbt.resources.Resources", "kbt.sim.presets.Preset"} <= set(plain)
    assert not list((tmp_path / "plain").glob("dataclasses-*"))
    for name in plain:
        assert cold[name] == plain[name], name
        assert warm[name] == plain[name], name
    assert set(cold) == set(warm) == set(plain)


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """An empty cache of this test's own, and fastclass as if nothing were loaded yet."""
    if not fastclass.SUPPORTED:
        pytest.skip("this Python's dataclasses does not compile through exec")
    monkeypatch.setenv("KBT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(fastclass, "_codes", None)
    return tmp_path / "cache"


def _make():
    @fastclass.dataclass(frozen=True, slots=True)
    class Point:
        x: int
        y: float = 0.5

    return Point


def _no_compile(*args, **kwargs):
    raise AssertionError("compiled, not taken from the cache")


def _check(Point):
    p = Point(1)
    assert (p.x, p.y, repr(p)) == (1, 0.5, "_make.<locals>.Point(x=1, y=0.5)")
    assert p == Point(1, 0.5) and p != Point(2) and hash(p) == hash(Point(1, 0.5))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.x = 2
    assert [f.name for f in dataclasses.fields(Point)] == ["x", "y"] and Point.__slots__ == ("x", "y")


def test_a_second_process_takes_every_method_from_the_cache(fresh, monkeypatch):
    _check(_make())
    (path,) = fresh.glob("dataclasses-*.marshal")
    codes = marshal.loads(path.read_bytes())
    assert codes and all(type(v) is CodeType for v in codes.values())
    assert any("def __init__(self,x:_type_x,y:_type_y=_dflt_y)" in k for k in codes)
    monkeypatch.setattr(fastclass, "_codes", None)  # another process
    monkeypatch.setattr(fastclass, "_compile", _no_compile)
    _check(_make())
    assert not hasattr(dataclasses, "exec")  # put back: builtins.exec again


@pytest.mark.parametrize("content", [b"", b"garbage", marshal.dumps([1, 2]), marshal.dumps({"a": "b"}),
                                     marshal.dumps({1: compile("1", "x", "eval")})],
                         ids=["empty", "garbage", "list", "not code", "not text"])
def test_a_bad_cache_file_is_compiled_again_and_rewritten(fresh, monkeypatch, content):
    fresh.mkdir(parents=True)
    path = Path(fastclass.cache_path())
    path.write_bytes(content)
    _check(_make())
    assert path.read_bytes() != content
    monkeypatch.setattr(fastclass, "_codes", None)
    monkeypatch.setattr(fastclass, "_compile", _no_compile)
    _check(_make())


def test_an_error_in_dataclasses_leaves_exec_as_it_was(fresh):
    with pytest.raises(TypeError, match="non-default argument"):
        @fastclass.dataclass
        class Bad:
            x: int = 1
            y: int
    assert not hasattr(dataclasses, "exec")


def test_an_unwritable_cache_still_makes_classes(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("KBT_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(fastclass, "_codes", None)
    _check(_make())

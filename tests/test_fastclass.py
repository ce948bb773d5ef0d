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

KBT_MODULES = "kbt.errors, kbt.nodes, kbt.resources, kbt.sim, kbt.sim.presets, kbt.sim.engine, kbt.sim.world"
FINGERPRINT = r"""
import dataclasses, inspect, json, os, re, sys, types
import kbt.fastclass as fc
fc.SUPPORTED = fc.FAST = {supported}
made, _make = [], fc._make
fc._make = lambda cls, *args: (made.append(f"{{cls.__module__}}.{{cls.__qualname__}}"), _make(cls, *args))[1]
import {modules}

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
            if hasattr(f, "__wrapped__"):  # (dataclasses' __repr__)
                out[name + ".__wrapped__"] = [code(f.__wrapped__.__code__), f.__wrapped__.__qualname__]
        else:  # field defaults, __match_args__, __slots__' members, the class's own attributes ...
            out[name] = repr(f)
    out["attributes in order"] = list(vars(k))
    return out

found = {{}}
for m in [m for m in sys.modules if m.startswith("{prefix}")]:
    for k in vars(sys.modules[m]).values():
        if isinstance(k, type) and dataclasses.is_dataclass(k) and k.__module__ == m:
            found[f"{{m}}.{{k.__qualname__}}"] = cls(k)
found["made by _make"] = sorted(made)
print(re.sub(r" at 0x[0-9a-f]+", "", json.dumps(found, sort_keys=True)))  # (addresses differ)
"""


def _fingerprint(supported: bool, cache_dir, modules: str = KBT_MODULES, prefix: str = "kbt.", path=None) -> dict:
    import json

    env = {**os.environ, "KBT_CACHE_DIR": str(cache_dir)}
    if path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(path), env.get("PYTHONPATH", "")])
    probe = FINGERPRINT.format(supported=supported, modules=modules, prefix=prefix)
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120,
                       check=True)
    return json.loads(r.stdout)


def test_kbts_dataclasses_are_exactly_those_dataclasses_makes(tmp_path):
    plain = _fingerprint(False, tmp_path / "plain")
    cold = _fingerprint(True, tmp_path / "cache")  # every text compiled, then stored
    assert list((tmp_path / "cache").glob("dataclasses-*.marshal"))
    warm = _fingerprint(True, tmp_path / "cache")  # every text from the cache; plain classes by _make
    assert plain.pop("made by _make") == []
    assert "kbt.nodes.Seq" not in cold.pop("made by _make")  # (Sel, of Seq's shape, may be: its codes are known)
    made = warm.pop("made by _make")
    if fastclass.FAST:  # (the classes of a plain `kbt sim`, among others)
        assert {"kbt.nodes.Seq", "kbt.nodes.Prob", "kbt.nodes.EntrySpec", "kbt.nodes.NodeSpec", "kbt.sim.world.World",
                "kbt.sim.engine.RunResult", "kbt.sim.engine.Trajectory", "kbt.errors.Problem"} <= set(made), made
    assert {"kbt.nodes.Seq", "kbt.nodes.Prob", "kbt.sim.world.World", "kbt.sim.engine.RunResult",
            "kbt.errors.Problem", "kbt.resources.Resources", "kbt.sim.presets.Preset"} <= set(plain)
    assert not list((tmp_path / "plain").glob("dataclasses-*"))
    for name in plain:
        assert cold[name] == plain[name], name
        assert warm[name] == plain[name], name
    assert set(cold) == set(warm) == set(plain)


# Classes at the edges of what kbt.fastclass._make makes itself (the rest: dataclasses): string annotations that
# name InitVar, KW_ONLY or ClassVar (by name, through the module, or as an alias), field options, slots over a
# base's slots, dataclass bases, a method of the class's own, no docstring, a __post_init__.
EDGES = '''
from __future__ import annotations
import dataclasses
import typing
from dataclasses import KW_ONLY, InitVar, field
from typing import ClassVar
from kbt.fastclass import dataclass
IV, IVI, CV = InitVar, InitVar[int], ClassVar[int]


class Base:
    __slots__ = ()


class SlotsBase:
    __slots__ = ("x",)


@dataclass(frozen=True, slots=True)
class Plain(Base):
    """Plain."""
    x: int
    y: tuple[int, ...] = ()
    z: float = field(default=0.5, compare=False, hash=True, repr=False, metadata={"a": 1})


@dataclass(frozen=True, slots=True)
class SameShape(Base):
    """Plain's shape, another class."""
    x: str
    y: list[int] = ()
    z: int = field(default=2, compare=False, hash=True, repr=False)


@dataclass(frozen=True)
class Posted:
    """With __post_init__, defaults only."""
    a: int = 1
    b: int = 2

    def __post_init__(self):
        pass


@dataclass(frozen=True)
class ByName:
    """InitVar by name."""
    x: int
    y: InitVar[int] = 0

    def __post_init__(self, y):
        pass


@dataclass(frozen=True)
class ByAlias:
    """InitVar by another name."""
    y: IV[int] = 0

    def __post_init__(self, y):
        pass


@dataclass(frozen=True)
class ThroughModule:
    """InitVar through dataclasses."""
    y: dataclasses.InitVar[int] = 0

    def __post_init__(self, y):
        pass


@dataclass(frozen=True)
class KwOnly:
    """KW_ONLY."""
    x: int
    _: KW_ONLY
    y: int = 1


@dataclass(frozen=True)
class ClassByName:
    """A ClassVar by name."""
    c: ClassVar[int] = 3
    y: int = 2


@dataclass(frozen=True)
class ClassThroughModule:
    """A ClassVar through typing."""
    d: typing.ClassVar[int] = 4
    y: int = 2


@dataclass(frozen=True)
class ClassByAlias:
    """A ClassVar by another name."""
    e: CV = 5
    y: int = 2


@dataclass(frozen=True)
class InitVarByAlias:
    """An InitVar[int] by another name."""
    y: IVI = 0

    def __post_init__(self, y):
        pass


@dataclass(frozen=True)
class Options:
    """Field options _make leaves to dataclasses."""
    x: list = field(default_factory=list)
    y: int = field(default=1, init=False)
    z: int = field(default=1, kw_only=True)


@dataclass(frozen=True)
class NoDoc:
    x: int


@dataclass(frozen=True)
class OwnRepr:
    """A __repr__ of its own."""
    x: int

    def __repr__(self):
        return "mine"


@dataclass(frozen=True)
class Child(Posted):
    """A dataclass base."""
    c: int = 3


@dataclass(frozen=True, slots=True)
class OverSlots(SlotsBase):
    """A base with slots."""
    x: int


@dataclass(frozen=True)
class One:
    """One field."""
    x: int


@dataclass(frozen=True, eq=False)
class NotEq:
    """Another option (One's shape)."""
    x: int
'''


def test_classes_at_the_edges_are_exactly_those_dataclasses_makes(tmp_path):
    (tmp_path / "edges.py").write_text(EDGES)
    args = {"modules": "edges", "prefix": "edges", "path": tmp_path}
    plain = _fingerprint(False, tmp_path / "plain", **args)
    cold = _fingerprint(True, tmp_path / "cache", **args)
    warm = _fingerprint(True, tmp_path / "cache", **args)
    made = [warm.pop("made by _make"), cold.pop("made by _make"), plain.pop("made by _make")]
    if fastclass.FAST:
        assert made == [["edges.One", "edges.Plain", "edges.Posted", "edges.SameShape"], ["edges.SameShape"], []]
    assert len(plain) == 18
    for name in plain:
        assert cold[name] == plain[name], name
        assert warm[name] == plain[name], name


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


def test_what_dataclasses_refuses_is_refused_though_a_class_of_its_shape_was_made(fresh):
    for default in ((), []):  # the second: dataclasses' ValueError, though the first made the shape known
        def make(default=default):
            @fastclass.dataclass(frozen=True, slots=True)
            class Pair:
                """Two fields."""
                x: int
                y: object = default
            return Pair

        if default == ():
            assert make()(1).y == () and make()(2).y == ()  # (made by _make the second time)
        else:
            with pytest.raises(ValueError, match="mutable default <class 'list'> for field y"):
                make()

"""`dataclasses.dataclass`, with the methods it writes compiled once and kept (kbt's start-up).

dataclasses writes each class's `__init__`, `__repr__`, `__eq__`, `__hash__`, `__setattr__`, ...
as source text and compiles it, one `exec` per method (CPython 3.11); compiling is about three
quarters of the millisecond a frozen dataclass costs to create, and `kbt sim` creates 20 of them
before it simulates.  `dataclass` here is dataclasses' own decorator, run while dataclasses'
`exec` takes the code compiled from each text from a cache (`dataclasses-*.marshal` in kbt's cache
folder, one file per Python build): the same text compiled the same way is the same code, so
the classes are exactly those dataclasses makes.  A text not in the cache is compiled as exec
would compile it and added; an unreadable or foreign cache file is ignored (and rewritten); where
dataclasses works otherwise (other Pythons), this is dataclasses.dataclass unchanged.

Even with every text cached, dataclasses' own work (the fields' checks, the texts, the regular
expression each string annotation is matched against) is 0.2 to 0.4 ms a class.  On 3.11, a frozen
class of the plainest kind (kbt's: `_plain_fields` says which) is made by `_make` from the six method
codes dataclasses compiled for its shape the first time, stored beside the texts: the same steps
_process_class takes for such a class, in its order, without the ones that cannot apply.
"""

from __future__ import annotations

import _thread  # (threading's own lock, without threading: 1 ms of a plain `kbt sim`'s start-up)
import abc
import builtins
import dataclasses
import marshal
import os
import sys
from types import CodeType, MemberDescriptorType

from .cache import cache_folder, sha256, store

# 3.11's dataclasses compiles through `exec(text, globals, locals)` in _create_fn (3.13 batches
# a class's methods into one exec of its own design): only there is the cache used.
SUPPORTED = sys.version_info[:2] in ((3, 10), (3, 11), (3, 12)) and hasattr(dataclasses, "_create_fn")
MAX_ENTRIES = 4096  # beyond, the file keeps only what this process used
FAST = SUPPORTED and sys.version_info[:2] == (3, 11)  # _make follows 3.11's _process_class
RECIPE = "\0frozen "  # cache keys of a class shape's method codes: "\0frozen " + the shape (_plain_fields)

_lock = _thread.RLock()
_codes: dict[str, CodeType] | None = None
_used: set[str] = set()
_compile = compile


def cache_path() -> str:
    build = sha256(f"{sys.version}\0{sys.implementation.cache_tag}\0{marshal.version}".encode()).hexdigest()[:16]
    # (v2: with shapes' codes, which an earlier kbt would take for a foreign file, and rewrite without them)
    return os.path.join(cache_folder(), f"dataclasses-v2-{sys.implementation.cache_tag}-{build}.marshal")


def _load() -> dict[str, CodeType]:
    try:
        with open(cache_path(), "rb") as f:
            codes = marshal.loads(f.read())
    except Exception:  # noqa: BLE001 (missing, truncated, garbage: compile again)
        return {}
    if not isinstance(codes, dict) or not all(
            type(k) is str and (type(v) is CodeType if not k.startswith(RECIPE) else
                                type(v) is tuple and len(v) == 6 and all(type(c) is CodeType for c in v))
            for k, v in codes.items()):
        return {}
    return codes


def _save(codes: dict[str, CodeType]) -> None:
    if len(codes) > MAX_ENTRIES:
        codes = {k: v for k, v in codes.items() if k in _used}
    try:
        data = marshal.dumps(codes)
    except ValueError:
        return
    store(cache_path(), data, prefix=".dataclasses-")


class _Exec:
    """builtins.exec for dataclasses' method texts, compiled code taken from (and added to) the cache."""

    def __init__(self, codes: dict[str, CodeType]):
        self.codes, self.added, self.order = codes, False, []

    def __call__(self, source, globals=None, locals=None):
        if type(source) is str:
            code = self.codes.get(source)
            if code is None:
                # as exec(text) compiles it in dataclasses (no __future__ flags of ours)
                code = self.codes[source] = _compile(source, "<string>", "exec", dont_inherit=True)
                self.added = True
            _used.add(source)
            self.order.append(code)
            source = code
        return builtins.exec(source, globals, locals)  # noqa: S102 (dataclasses' own texts)


def dataclass(cls=None, /, **kwargs):
    """dataclasses.dataclass(cls, **kwargs), its generated methods' code from the cache."""

    def wrap(cls):
        if not SUPPORTED:
            return dataclasses.dataclass(**kwargs)(cls)
        global _codes
        with _lock:
            if _codes is None:
                _codes = _load()
            plain = _plain_fields(cls, kwargs) if FAST else None
            if plain is not None:
                key = RECIPE + repr(plain[1])
                codes = _codes.get(key)
                if codes is not None:
                    _used.add(key)
                    return _make(cls, plain[0], codes, kwargs.get("slots", False))
            run = _Exec(_codes)
            dataclasses.exec = run  # a module global: found before the builtin
            try:
                out = dataclasses.dataclass(**kwargs)(cls)
            finally:
                del dataclasses.exec
            if plain is not None and len(run.order) == 6:  # __init__, __repr__, __eq__, __setattr__, __delattr__, __hash__
                _codes[key] = tuple(run.order)
                _used.add(key)
                run.added = True
            if run.added:
                _save(_codes)
        return out

    return wrap if cls is None else wrap(cls)


def _special(value, typing) -> bool:
    """Whether dataclasses' string-annotation check would take `value` for KW_ONLY, an InitVar or a ClassVar."""
    return (value is dataclasses.KW_ONLY or value is dataclasses.InitVar or type(value) is dataclasses.InitVar
            or (typing is not None and (value is typing.ClassVar or (
                type(value) is typing._GenericAlias and value.__origin__ is typing.ClassVar))))


_GENERATED = ("__init__", "__repr__", "__eq__", "__setattr__", "__delattr__", "__hash__", "__match_args__",
              "__slots__", "__getstate__", "__setstate__")


def _plain_fields(cls, kwargs) -> tuple[list, tuple] | None:
    """For a class `_make` makes as dataclass(cls, **kwargs) would: its (name, annotation, class attribute)
    per field, and its shape (what the texts of its methods depend on); otherwise None, and dataclasses
    makes it (anything else: other options, dataclass bases, a method of its own, no docstring, string
    annotations that might name KW_ONLY, InitVar or ClassVar, any field dataclasses would refuse ...)."""
    if kwargs.get("frozen") is not True or not set(kwargs) <= {"frozen", "slots"}:
        return None
    module = sys.modules.get(cls.__module__)
    own = cls.__dict__
    if module is None or not cls.__doc__ or any(name in own for name in _GENERATED) \
            or any(hasattr(b, "__dataclass_fields__") or b.__dict__.get("__slots__") for b in cls.__mro__[1:-1]):
        return None
    annotations = own.get("__annotations__", {})
    if any(isinstance(v, dataclasses.Field) and k not in annotations for k, v in own.items()):
        return None
    typing = sys.modules.get("typing")
    namespace = vars(module)
    items, shape = [], []
    for name, annotation in annotations.items():
        if type(annotation) is not str or name == "self":
            return None
        # dataclasses' test of a string annotation: its first name looked up in the module (`m.name`: in m,
        # if m is dataclasses or typing), then compared with KW_ONLY, InitVar and ClassVar
        match = dataclasses._MODULE_IDENTIFIER_RE.match(annotation)
        if match and match.group(1):
            prefix = namespace.get(match.group(1))
            if prefix is dataclasses or (prefix is typing and typing is not None):
                return None
        elif match and _special(namespace.get(match.group(2)), typing):
            return None
        attr = getattr(cls, name, dataclasses.MISSING)
        if isinstance(attr, dataclasses.Field):
            if attr.default_factory is not dataclasses.MISSING or attr.kw_only is not dataclasses.MISSING \
                    or not attr.init:
                return None
            default, flags = attr.default, (attr.repr, attr.compare, attr.compare if attr.hash is None else attr.hash)
        else:
            default = dataclasses.MISSING if isinstance(attr, MemberDescriptorType) else attr
            flags = (True, True, True)
        if default is not dataclasses.MISSING and default.__class__.__hash__ is None:
            return None  # (dataclasses' ValueError: a mutable default.  Its TypeError, a field without a
            # default after one with, needs no test: no class of that shape was ever made)
        items.append((name, annotation, attr))
        shape.append((name, default is not dataclasses.MISSING, *map(bool, flags)))
    return items, (tuple(shape), hasattr(cls, "__post_init__"), bool(kwargs.get("slots")))


def _method(code: CodeType, module_globals: dict, local_values: dict):
    """_create_fn's function, from its compiled text."""
    ns: dict = {}
    builtins.exec(code, module_globals, ns)  # noqa: S102 (dataclasses' own text, compiled)
    return ns["__create_fn__"](**local_values)


def _make(cls, items: list, codes: tuple, slots: bool):
    """dataclasses._process_class(cls, frozen=True, slots=slots, the rest their defaults) for a class
    `_plain_fields` accepted, the methods made from `codes`: its steps, in its order (3.11)."""
    d = dataclasses
    module_globals = sys.modules[cls.__module__].__dict__
    cls.__dataclass_params__ = d._DataclassParams(True, True, True, False, False, True)
    fields = {}
    for name, annotation, attr in items:
        f = attr if isinstance(attr, d.Field) else d.field(default=attr if not isinstance(
            attr, MemberDescriptorType) else d.MISSING)
        f.name, f.type, f._field_type = name, annotation, d._FIELD
        if f.kw_only is d.MISSING:
            f.kw_only = False
        fields[name] = f
    for f in fields.values():
        if isinstance(getattr(cls, f.name, None), d.Field):
            if f.default is d.MISSING:
                delattr(cls, f.name)
            else:
                setattr(cls, f.name, f.default)
    cls.__dataclass_fields__ = fields
    listed = list(fields.values())

    def add(name, value):
        if isinstance(value, type(add)):
            value.__qualname__ = f"{cls.__qualname__}.{value.__name__}"
        setattr(cls, name, value)

    init_locals = {f"_type_{f.name}": f.type for f in listed}
    init_locals.update({"MISSING": d.MISSING, "_HAS_DEFAULT_FACTORY": d._HAS_DEFAULT_FACTORY,
                        "__dataclass_builtins_object__": object})
    init_locals.update({f"_dflt_{f.name}": f.default for f in listed if f.default is not d.MISSING})
    init_locals["_return_type"] = None
    add("__init__", _method(codes[0], module_globals, init_locals))
    add("__repr__", d._recursive_repr(_method(codes[1], module_globals, {})))
    add("__eq__", _method(codes[2], module_globals, {}))
    frozen_locals = {"cls": cls, "FrozenInstanceError": d.FrozenInstanceError}
    add("__setattr__", _method(codes[3], module_globals, frozen_locals))
    add("__delattr__", _method(codes[4], module_globals, frozen_locals))
    add("__hash__", _method(codes[5], module_globals, {}))
    add("__match_args__", tuple(fields))
    if slots:
        cls = d._add_slots(cls, True, False)
    abc.update_abstractmethods(cls)
    return cls

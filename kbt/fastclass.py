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
"""

from __future__ import annotations

import _thread  # (threading's own lock, without threading: 1 ms of a plain `kbt sim`'s start-up)
import builtins
import dataclasses
import marshal
import os
import sys
from types import CodeType

from .cache import cache_folder, sha256, store

# 3.11's dataclasses compiles through `exec(text, globals, locals)` in _create_fn (3.13 batches
# a class's methods into one exec of its own design): only there is the cache used.
SUPPORTED = sys.version_info[:2] in ((3, 10), (3, 11), (3, 12)) and hasattr(dataclasses, "_create_fn")
MAX_ENTRIES = 4096  # beyond, the file keeps only what this process used

_lock = _thread.RLock()
_codes: dict[str, CodeType] | None = None
_used: set[str] = set()
_compile = compile


def cache_path() -> str:
    build = sha256(f"{sys.version}\0{sys.implementation.cache_tag}\0{marshal.version}".encode()).hexdigest()[:16]
    return os.path.join(cache_folder(), f"dataclasses-{sys.implementation.cache_tag}-{build}.marshal")


def _load() -> dict[str, CodeType]:
    try:
        with open(cache_path(), "rb") as f:
            codes = marshal.loads(f.read())
    except Exception:  # noqa: BLE001 (missing, truncated, garbage: compile again)
        return {}
    if not isinstance(codes, dict) or not all(type(k) is str and type(v) is CodeType for k, v in codes.items()):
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
        self.codes, self.added = codes, False

    def __call__(self, source, globals=None, locals=None):
        if type(source) is str:
            code = self.codes.get(source)
            if code is None:
                # as exec(text) compiles it in dataclasses (no __future__ flags of ours)
                code = self.codes[source] = _compile(source, "<string>", "exec", dont_inherit=True)
                self.added = True
            _used.add(source)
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
            run = _Exec(_codes)
            dataclasses.exec = run  # a module global: found before the builtin
            try:
                out = dataclasses.dataclass(**kwargs)(cls)
            finally:
                del dataclasses.exec
            if run.added:
                _save(_codes)
        return out

    return wrap if cls is None else wrap(cls)

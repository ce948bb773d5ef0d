"""Cache keys computed without hashlib, and the compiled core's key remembered by its sources' stat."""

from __future__ import annotations

import hashlib
import os
import random
import shutil
from pathlib import Path

import pytest

from kbt import cache
from kbt.sim import native


@pytest.mark.parametrize("n", [0, 1, 55, 56, 63, 64, 65, 1000, 133_000])
def test_kbts_sha256_is_hashlibs(n):
    data = random.Random(n).randbytes(n)
    assert cache.sha256(data).hexdigest() == hashlib.sha256(data).hexdigest()
    h = cache.sha256()
    for i in range(0, n, 777):
        h.update(data[i:i + 777])
    assert h.hexdigest() == hashlib.sha256(data).hexdigest()


@pytest.fixture
def sources(tmp_path, monkeypatch):
    """Copies of the core's sources, older than FRESH_NS (so their digest may be remembered), and a cache of
    this test's own."""
    folder = tmp_path / "src"
    folder.mkdir()
    copies = []
    for p in map(Path, native.SOURCES + native.HEADERS):
        copy = folder / f"{p.parent.name}-{p.name}"
        shutil.copyfile(p, copy)
        copies.append(copy)
    monkeypatch.setattr(native, "SOURCES", copies[:len(native.SOURCES)])
    monkeypatch.setattr(native, "HEADERS", copies[len(native.SOURCES):])
    monkeypatch.setenv("KBT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(cache, "FRESH_NS", 0)  # (the copies were just written)
    return copies


def oracle() -> str:
    """The key from first principles: SHA-256 over each source's name and bytes, then the flags, the
    compiler, the platform and the kind of build (profile-guided with its training's version, or plain)."""
    h = hashlib.sha256()
    for p in map(Path, native.SOURCES + native.HEADERS):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    build = f"pgo{native.TRAIN_VERSION}" if native._pgo_wanted(native._find_compiler()) else "plain"
    h.update("\0".join((" ".join(native.FLAGS), native._compiler_identity(), os.uname().machine,
                        native.sys.platform, build)).encode())
    return h.hexdigest()


def memos(tmp_path):
    folder = tmp_path / "cache" / "stamps"
    return sorted(folder.iterdir()) if folder.exists() else []


def test_the_core_key_is_the_sources_digest_and_is_remembered(sources, tmp_path, monkeypatch):
    want = oracle()
    assert native.core_key() == want
    (memo,) = memos(tmp_path)
    assert memo.read_text() == want
    monkeypatch.setattr(native, "sha256", lambda *a: pytest.fail("the sources were hashed again"))
    assert native.core_key() == want  # from the memo: no source read


def test_a_changed_source_changes_the_key_even_with_its_size_and_mtime_kept(sources, tmp_path):
    before = native.core_key()
    for p in sources:
        st = p.stat()
        data = p.read_bytes()
        i = data.index(b"\n") - 1  # the first line's last byte
        changed = data[:i] + (b"X" if data[i:i + 1] != b"X" else b"Y") + data[i + 1:]
        p.write_bytes(changed)
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # (the change time still moves)
        assert p.stat().st_size == st.st_size and p.stat().st_mtime_ns == st.st_mtime_ns
        key = native.core_key()
        assert key != before and key == oracle(), p.name
        p.write_bytes(data)
        assert native.core_key() == before, p.name


def test_flags_and_the_compiler_are_in_the_key(sources, tmp_path, monkeypatch):
    before = native.core_key()
    flags = native.FLAGS
    monkeypatch.setattr(native, "FLAGS", [*flags, "-DX"])
    assert native.core_key() != before
    monkeypatch.setattr(native, "FLAGS", flags)
    assert native.core_key() == before
    # another compiler: a wrapper script of another size, then the same script grown (an upgrade)
    cc = tmp_path / "cc"
    cc.write_text("#!/bin/sh\nexec gcc \"$@\"\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    other = native.core_key()
    assert other != before and other == oracle()
    cc.write_text("#!/bin/sh\n# 2.0\nexec gcc \"$@\"\n")
    assert native.core_key() not in (before, other)


@pytest.mark.parametrize("content", ["", "zz" * 32, "0" * 63, "not hex at all", "\x80"])
def test_a_bad_memo_is_computed_again(sources, tmp_path, content):
    want = native.core_key()
    (memo,) = memos(tmp_path)
    memo.write_bytes(content.encode("latin-1"))
    assert native.core_key() == want
    assert memo.read_text() == want  # and written again


def test_freshly_changed_sources_are_not_remembered(sources, tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "FRESH_NS", 2_000_000_000)
    assert native.core_key() == oracle()
    assert memos(tmp_path) == []


def test_an_unwritable_cache_still_keys_the_core(sources, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("KBT_CACHE_DIR", str(blocker / "cache"))
    assert native.core_key() == oracle()


def test_the_profile_guided_and_the_plain_core_have_their_own_keys(sources, monkeypatch):
    monkeypatch.delenv("KBT_PGO", raising=False)
    gcc = native._pgo_wanted(native._find_compiler())  # GCC: a guided build unless KBT_PGO=0
    guided = native.core_key()
    monkeypatch.setenv("KBT_PGO", "0")
    plain = native.core_key()
    assert plain == oracle()
    assert (plain != guided) == gcc
    monkeypatch.setattr(native, "TRAIN_VERSION", native.TRAIN_VERSION + "x")  # another training workload
    assert native.core_key() == plain
    monkeypatch.delenv("KBT_PGO")
    assert native.core_key() == oracle()
    assert (native.core_key() != guided) == gcc


def test_cache_dir_follows_its_environment_when_remembered(monkeypatch, tmp_path):
    # remembered by KBT_CACHE_DIR, XDG_CACHE_HOME and HOME: any change to them is seen at once
    import itertools

    from kbt import cache

    combos = list(itertools.product([None, "", str(tmp_path / "k")], [None, "", str(tmp_path / "x")],
                                    [None, str(tmp_path / "h1"), str(tmp_path / "h2")]))
    want = {}
    for combo in combos:
        for name, value in zip(("KBT_CACHE_DIR", "XDG_CACHE_HOME", "HOME"), combo):
            if value is None:
                monkeypatch.delenv(name, raising=False)
            else:
                monkeypatch.setenv(name, value)
        try:
            want[combo] = cache._cache_folder()
        except RuntimeError:  # (no HOME and no passwd entry: Path.home() cannot say)
            want[combo] = None
    for combo in [*combos, *reversed(combos), *combos]:
        for name, value in zip(("KBT_CACHE_DIR", "XDG_CACHE_HOME", "HOME"), combo):
            if value is None:
                monkeypatch.delenv(name, raising=False)
            else:
                monkeypatch.setenv(name, value)
        if want[combo] is not None:
            assert cache.cache_folder() == want[combo], combo
            assert cache.cache_dir() == Path(want[combo]), combo
    monkeypatch.setenv("HOME", str(tmp_path / "h1"))
    monkeypatch.delenv("KBT_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert cache.cache_dir() == tmp_path / "h1" / ".cache" / "kbt"


@pytest.mark.skipif(os.name != "posix", reason="shutil's own elsewhere")
def test_the_compiler_is_found_on_path_as_shutil_which_finds_it(tmp_path, monkeypatch):
    # native._which (no shutil at start-up) against shutil.which, over a table of PATHs and names
    for name, mode in (("a/cc", 0o755), ("a/plain", 0o644), ("b/cc", 0o755), ("b/gcc", 0o755), ("c/cc/x", 0o755),
                       ("d/gcc", 0o700)):
        f = tmp_path / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("#!/bin/sh\n")
        f.chmod(mode)
    (tmp_path / "d" / "cc").symlink_to(tmp_path / "b" / "cc")
    (tmp_path / "d" / "dangling").symlink_to(tmp_path / "nowhere")
    monkeypatch.chdir(tmp_path / "a")
    folders = [str(tmp_path / d) for d in "abcd"]
    paths = [None, "", ":", os.pathsep.join(folders), os.pathsep.join(reversed(folders)),
             os.pathsep.join([folders[2], folders[0], folders[2]]), f"{folders[3]}{os.pathsep}", "nowhere:.",
             os.pathsep.join([str(tmp_path / "a" / "cc"), folders[1]])]
    names = ["cc", "gcc", "plain", "dangling", "x", "./cc", "./plain", str(tmp_path / "b" / "gcc"), "c", "nothing",
             str(tmp_path / "c" / "cc"), "../d/cc"]
    found = 0
    for path in paths:
        if path is None:
            monkeypatch.delenv("PATH", raising=False)
        else:
            monkeypatch.setenv("PATH", path)
        for name in names:
            want = shutil.which(name)
            assert native._which(name) == want, (path, name)
            found += want is not None
    assert found > 20  # (the table finds something: the comparison is not of Nones)


def test_find_spec_is_importlibs():
    # kbt.cache.find_spec (no importlib.util at start-up) against importlib.util.find_spec, in a fresh
    # interpreter: modules not imported yet (a package, a module, an extension, none), imported, dotted
    import subprocess
    import sys

    probe = """
import sys
from kbt.cache import find_spec
names = ["json", "tomllib", "this", "_ctypes", "kbt_no_such_module", "email", "os", "os.path", "sys", "lark", "kbt"]
names += [n for n in sys.builtin_module_names if n not in sys.modules][:3]  # (found by the first finder)
ours = [find_spec(n) for n in names]
import importlib.util
for n, a in zip(names, ours):
    b = importlib.util.find_spec(n)
    same = (a is None) == (b is None) and (a is None or (a.name, a.origin, type(a.loader), a.parent,
            a.submodule_search_locations, a.has_location, a.cached) == (b.name, b.origin, type(b.loader),
            b.parent, b.submodule_search_locations, b.has_location, b.cached))
    print(n, a is not None, same)
"""
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    lines = [line.split() for line in r.stdout.splitlines()]
    assert [n for n, _, same in lines if same != "True"] == [], r.stdout
    assert {n for n, found, _ in lines if found == "False"} == {"kbt_no_such_module"}

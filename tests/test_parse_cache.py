"""The parser's tables come from kbt's cache: same trees and same errors as a freshly built parser."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from kbt import parse
from kbt.errors import TreeError

TREES = Path(__file__).resolve().parents[1] / "trees"
GOOD = [(TREES / name).read_text() for name in ("paper_fig5.bt", "forward.bt")]
BAD = ["seq(move(forward)", "seq(move(forward),, fixed(success))", "seq(move(forward)) )", "seq(@)", "",
       "sel(if(gt(food_dist 0.5)))", "repeat(3, 4"]


def outcomes(texts):
    out = []
    for t in texts:
        try:
            out.append(("ok", repr(parse.parse_tree(t, "t.bt"))))
        except TreeError as e:
            out.append(("error", str(e)))
    return out


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KBT_CACHE_DIR", str(tmp_path / "cache"))
    parse._parser.cache_clear()
    yield tmp_path / "cache"
    parse._parser.cache_clear()


def entries(folder: Path) -> list[Path]:
    return sorted(folder.glob("parser-*.lark")) if folder.exists() else []


def test_cached_parser_parses_and_fails_alike(cache):
    fresh = outcomes(GOOD + BAD)  # builds, and writes the entry
    assert len(entries(cache)) == 1
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temporary left behind
    parse._parser.cache_clear()
    loaded = outcomes(GOOD + BAD)  # loads the entry
    assert loaded == fresh
    assert any(kind == "error" for kind, _ in fresh) and any(kind == "ok" for kind, _ in fresh)


def test_bad_entry_is_rebuilt(cache):
    outcomes(GOOD)
    (entry,) = entries(cache)
    fresh = outcomes(BAD)
    entry.write_bytes(b"not a parser")
    parse._parser.cache_clear()
    assert outcomes(BAD) == fresh
    parse._parser.cache_clear()
    assert outcomes(GOOD + BAD) == outcomes(GOOD + BAD)
    assert entry.read_bytes() != b"not a parser"  # rewritten


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_cache_still_parses(cache):
    cache.parent.mkdir(exist_ok=True)
    cache.mkdir()
    cache.chmod(0o500)
    try:
        assert outcomes(GOOD)[0][0] == "ok"
        assert entries(cache) == []
    finally:
        cache.chmod(0o700)


def test_unwritable_cache_path_still_parses(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("KBT_CACHE_DIR", str(blocker / "cache"))  # under a regular file: cannot be created
    parse._parser.cache_clear()
    try:
        assert outcomes(GOOD)[0][0] == "ok"
    finally:
        parse._parser.cache_clear()


def test_a_cached_entry_is_loaded_not_rebuilt(cache, monkeypatch):
    fresh = outcomes(GOOD + BAD)
    (entry,) = entries(cache)
    assert len(entry.name) == len("parser-") + 16 + len(".lark")
    parse._parser.cache_clear()

    def no_build(*args):
        raise AssertionError("rebuilt although the cache holds the parser")

    monkeypatch.setattr(parse, "_save_parser", no_build)
    assert outcomes(GOOD + BAD) == fresh


def test_the_cache_directory_is_created_with_its_parents(tmp_path, monkeypatch):
    folder = tmp_path / "a" / "b" / "cache"
    monkeypatch.setenv("KBT_CACHE_DIR", str(folder))
    parse._parser.cache_clear()
    try:
        assert outcomes(GOOD)[0][0] == "ok"
        assert len(entries(folder)) == 1
        assert [p.name for p in folder.iterdir()] == [entries(folder)[0].name]  # no temporary left
    finally:
        parse._parser.cache_clear()


def test_a_failed_move_into_place_leaves_no_temporary(cache, monkeypatch):
    def refuse(src, dst):
        raise OSError("no")

    monkeypatch.setattr(os, "replace", refuse)
    assert outcomes(GOOD)[0][0] == "ok"
    assert list(cache.iterdir()) == []

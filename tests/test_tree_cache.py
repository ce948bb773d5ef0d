"""kbt's cache of parsed trees (kbt.treecache, used by kbt.io.read_tree).

The oracle is the parser itself: a tree from the cache is the tree parse_tree returns for the same
text, probm tags included; errors always come from the parser; any change to what a parse depends
on (the grammar, kbt's parser and node sources, lark) means a new entry, never a stale one.
"""

from __future__ import annotations

import dataclasses
import marshal
import os
import pickle
import random
import subprocess
import sys
from pathlib import Path

import pytest

from kbt import parse, treecache
from kbt.errors import TreeError
from kbt.format import format_tree
from kbt.io import read_tree
from kbt.nodes import Node, Prob
from kbt.randtree import random_tree

ROOT = Path(__file__).resolve().parents[1]
TREES = sorted((ROOT / "trees").rglob("*.bt"))


def dump(node) -> object:
    """Everything about a tree, the probm tags (left out of ==) included."""
    if isinstance(node, (list, tuple)):
        return [dump(n) for n in node]
    if not dataclasses.is_dataclass(node):
        return (type(node).__name__, repr(node))
    fields = [(f.name, dump(getattr(node, f.name))) for f in dataclasses.fields(node)]
    return (type(node).__name__, fields, getattr(node, "tag", None) if isinstance(node, Prob) else None)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KBT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("KBT_TREE_CACHE", raising=False)
    treecache._salt.cache_clear()
    yield tmp_path / "cache" / "trees"
    treecache._salt.cache_clear()


def entries(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.marshal")) if folder.exists() else []


def _no_parser(*args, **kwargs):
    raise AssertionError("the parser was used")


def _texts() -> list[str]:
    rng = random.Random(3)
    texts = [p.read_text() for p in TREES]
    texts += [format_tree(random_tree(rng, max_depth=rng.randint(1, 6))) for _ in range(40)]
    texts.append("# a comment\nprobm3(0.5, 0.25, mf(), probm2(1, mr(), ml()), ml())  # tagged 0 and 1\n")
    return texts


def test_a_cached_tree_is_the_parsers_tree(cache, tmp_path, monkeypatch):
    texts = _texts()
    paths = []
    for i, text in enumerate(texts):
        p = tmp_path / f"t{i}.bt"
        p.write_text(text)
        paths.append(p)
    fresh = [dump(parse.parse_tree(t)) for t in texts]
    assert [dump(read_tree(str(p))) for p in paths] == fresh  # misses: parsed and stored
    assert len(entries(cache)) == len(set(texts))
    monkeypatch.setattr(parse, "parse_tree", _no_parser)
    monkeypatch.setattr(parse, "_parser", _no_parser)
    assert [dump(read_tree(str(p))) for p in paths] == fresh  # hits
    assert any(isinstance(n, Prob) and n.tag == 1 for n in [read_tree(str(paths[-1])).children[1]])


def test_errors_come_from_the_parser_every_time(cache, tmp_path):
    bad = tmp_path / "bad.bt"
    good_then_bad = tmp_path / "edit.bt"
    bad.write_text("seqm2(mf(),\n  frob())\n")
    good_then_bad.write_text("seqm2(mf(), ml())\n")
    read_tree(str(good_then_bad))
    good_then_bad.write_text("seqm2(mf(), ml(3))\n")  # an edit: a new text, not the cached tree
    for path, where in ((bad, "bad.bt:2:3: unknown node 'frob'"), (good_then_bad, "edit.bt:1:13: ml takes")):
        for _ in range(2):
            with pytest.raises(TreeError) as err:
                read_tree(str(path))
            assert str(err.value).startswith(str(path.parent / where)), str(err.value)
    assert len(entries(cache)) == 1  # only the tree that parsed


def test_a_changed_grammar_is_not_answered_from_the_cache(cache, tmp_path, monkeypatch):
    tree = tmp_path / "comma.bt"
    tree.write_text("seqm2(mf(), ml(),)\n")  # a trailing comma: allowed by kbt's grammar
    read_tree(str(tree))
    strict = tmp_path / "kbt.lark"
    text = parse.grammar_path().read_text()
    assert '[arg ("," arg)* [","]]' in text
    strict.write_text(text.replace('[arg ("," arg)* [","]]', '[arg ("," arg)*]'))
    try:
        monkeypatch.setattr(treecache, "grammar_file", lambda: str(strict))  # (parse's grammar_path is its Path)
        treecache._salt.cache_clear()
        parse._parser.cache_clear()
        with pytest.raises(TreeError, match=r"comma\.bt:1:18: unexpected '\)'"):
            read_tree(str(tree))
    finally:  # the real grammar's parser again, for the tests that follow
        monkeypatch.undo()
        parse._parser.cache_clear()


@pytest.mark.parametrize("changed", [*treecache._SOURCES, "grammar", "lark", "python"])
def test_the_key_covers_everything_a_parse_depends_on(cache, tmp_path, monkeypatch, changed):
    before = treecache.entry_path("mf()")
    package = Path(treecache.__file__).resolve().parent
    if changed in treecache._SOURCES:
        copy = tmp_path / "kbt"
        copy.mkdir()
        for name in treecache._SOURCES:
            data = (package / name).read_bytes()
            (copy / name).write_bytes(data + b"\n# changed\n" if name == changed else data)
        (tmp_path / "grammars").mkdir()  # (where the source tree's grammar is, from the copy)
        (tmp_path / "grammars" / "kbt.lark").write_bytes(treecache.grammar_path().read_bytes())
        monkeypatch.setattr(treecache, "__file__", str(copy / "treecache.py"))
    elif changed == "grammar":
        g = tmp_path / "kbt.lark"
        g.write_bytes(treecache.grammar_path().read_bytes() + b"\n// changed\n")
        monkeypatch.setattr(treecache, "grammar_file", lambda: str(g))
    elif changed == "lark":
        real = treecache._lark_init()
        monkeypatch.setattr(treecache, "_lark_init", lambda: real.replace(b"__version__", b"__version__ = '0'; _x"))
    else:
        monkeypatch.setattr(sys, "version", sys.version + " (another build)")
    treecache._salt.cache_clear()
    assert treecache.entry_path("mf()") not in (before, None)
    assert treecache.entry_path("mf() ") != treecache.entry_path("mf()")


@pytest.mark.parametrize("content", [
    b"", b"garbage", b"\x80\x05\x95",  # empty, not a pickle, truncated
    pickle.dumps({"a": 1}), pickle.dumps("mf()"),  # a pickle, but not a tree
    pickle.dumps(os.system),  # a pickle naming a function outside kbt.nodes: refused, never called
    b"cos\nsystem\n(S'echo owned > owned.txt'\ntR.",
    # marshal, as the entries are ((tree, image)), but not a tree of kbt's nodes
    *(marshal.dumps((t, None)) for t in [
        {"a": 1}, "mf()", ["system", "echo owned > owned.txt"], ["Node"], ["field", 1], ["Move"], ["Move", 1, 2], [],
        ["Seq", [["Fixed", ["Status", 7]]]], ["Seq", ({"x": 1},)], ["Status", 1], compile("1", "", "eval")]),
    marshal.dumps((["Seq", (["Move", 0],)], None))[:-3], marshal.dumps(["Move", 0]),
], ids=["empty", "garbage", "truncated", "dict", "str", "function", "call", "m-dict", "m-str", "m-os-name",
        "m-base", "m-function", "m-no-field", "m-extra-field", "m-empty", "m-bad-enum", "m-dict-inside", "m-not-node",
        "m-code", "m-truncated", "m-no-image"])
def test_a_bad_entry_is_parsed_again_and_rewritten(cache, tmp_path, monkeypatch, content):
    monkeypatch.chdir(tmp_path)
    tree = tmp_path / "t.bt"
    tree.write_text("probm2(0.5, mf(), ml())\n")
    want = dump(read_tree(str(tree)))
    (entry,) = entries(cache)
    entry.write_bytes(content)
    assert dump(read_tree(str(tree))) == want
    assert not (tmp_path / "owned.txt").exists()
    assert entry.read_bytes() != content  # rewritten by the parse
    assert dump(treecache.load(tree.read_text())) == want


def test_an_unwritable_cache_still_reads_trees(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("KBT_CACHE_DIR", str(blocker / "cache"))  # under a file: cannot be created
    treecache._salt.cache_clear()
    tree = tmp_path / "t.bt"
    tree.write_text("seqm2(mf(), ml())\n")
    assert dump(read_tree(str(tree))) == dump(parse.parse_tree("seqm2(mf(), ml())"))
    assert treecache.load(tree.read_text()) is None


def test_the_cache_can_be_turned_off(cache, tmp_path, monkeypatch):
    monkeypatch.setenv("KBT_TREE_CACHE", "0")
    tree = tmp_path / "t.bt"
    tree.write_text("mf()\n")
    read_tree(str(tree))
    assert entries(cache) == []


def test_pruning_keeps_the_most_recently_used(cache, monkeypatch):
    monkeypatch.setattr(treecache, "PRUNE_AT", 6)
    monkeypatch.setattr(treecache, "KEEP", 3)
    texts = [f"repeat({n}, mf())" for n in range(1, 12)]
    for i, t in enumerate(texts):
        treecache.store(t, parse.parse_tree(t))
        path = treecache.entry_path(t)
        os.utime(path, (1000 + i, 1000 + i))  # distinct ages, oldest first
        assert len(entries(cache)) < 6
    used = texts[-3]
    old = cache / "0123456789abcdef0123456789abcdef.pickle"  # an entry of the earlier format: pruned by its age too
    old.write_bytes(b"x")
    os.utime(old, (999, 999))
    assert treecache.load(used) is not None  # a hit counts as a use
    treecache.store("mf()", parse.parse_tree("mf()"))
    kept = [t for t in texts if treecache.entry_path(t).exists()]
    assert used in kept and texts[0] not in kept and not old.exists()
    assert not [p for p in cache.iterdir() if p.suffix == ".tmp"]


PROBE = """
import sys
from kbt.io import read_tree
print(repr(read_tree(sys.argv[1])), "lark" in sys.modules)
"""


def test_concurrent_processes_share_entries_safely(cache, tmp_path):
    tree = tmp_path / "t.bt"
    tree.write_text(TREES[0].read_text())
    env = {**os.environ, "KBT_CACHE_DIR": str(cache.parent)}
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, str(tree)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    trees = {o.rsplit(" ", 1)[0] for o, _ in outs}
    assert trees == {repr(parse.parse_tree(tree.read_text()))}
    assert len(entries(cache)) == 1 and not [p for p in cache.iterdir() if p.suffix == ".tmp"]
    again = subprocess.run([sys.executable, "-c", PROBE, str(tree)], env=env, capture_output=True, text=True,
                           timeout=120, check=True)
    assert again.stdout.split()[-1] == "False"  # a hit: lark not imported
    assert isinstance(treecache.load(tree.read_text()), Node)


def test_the_key_names_every_kbt_module_the_parser_imports():
    # the parse's result can change with any of them: kbt.parse and what it imports, transitively
    import ast

    package = Path(treecache.__file__).resolve().parent
    seen, todo = set(), ["parse.py"]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for node in ast.walk(ast.parse((package / name).read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                todo.append(node.module.replace(".", "/") + ".py")
    assert seen >= {"parse.py", "nodes.py", "treecache.py"}
    assert seen - {"cache.py"} <= set(treecache._SOURCES)  # (cache.py: where the cache is, not what it holds)


def test_an_entry_naming_another_module_is_refused(cache, tmp_path):
    # a pickle of another tree whose classes claim another module than kbt.nodes: not loaded
    tree = tmp_path / "t.bt"
    tree.write_text("mf()\n")
    read_tree(str(tree))
    (entry,) = entries(cache)
    other = pickle.dumps(parse.parse_tree("seqm2(ml(), mr())"), protocol=pickle.HIGHEST_PROTOCOL)
    assert b"kbt.nodes" in other
    entry.write_bytes(other.replace(b"kbt.nodes", b"kbt.nodez"))
    assert dump(read_tree(str(tree))) == dump(parse.parse_tree("mf()"))


def test_a_cache_where_times_cannot_be_set_still_answers(cache, tmp_path, monkeypatch):
    tree = tmp_path / "t.bt"
    tree.write_text("mf()\n")
    want = dump(read_tree(str(tree)))

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(treecache.os, "utime", refuse)
    monkeypatch.setattr(parse, "parse_tree", _no_parser)
    assert dump(read_tree(str(tree))) == want  # from the cache, though it could not be marked as used


def test_a_failed_move_into_place_leaves_no_temporary(cache, monkeypatch):
    treecache.entry_path("mf()")  # the key first: its sources' memo (kbt.cache) is moved into place too
    moved = []

    def fail(src, dst):
        moved.append((Path(src), Path(dst)))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(treecache.os, "replace", fail)
    treecache.store("mf()", parse.parse_tree("mf()"))
    ((src, dst),) = moved
    assert src.parent == dst.parent == cache  # (a rename within one folder: atomic)
    assert not src.exists() and list(cache.iterdir()) == []


def test_pruning_goes_on_past_an_entry_another_process_removed(cache, monkeypatch):
    monkeypatch.setattr(treecache, "PRUNE_AT", 6)
    monkeypatch.setattr(treecache, "KEEP", 2)
    real_unlink, failed = os.unlink, []

    def racing_unlink(path):
        if not failed:
            failed.append(path)
            real_unlink(path)  # the other process was first
            raise FileNotFoundError(2, "No such file or directory", path)
        real_unlink(path)

    texts = [f"repeat({n}, mf())" for n in range(1, 7)]
    for i, t in enumerate(texts[:-1]):
        treecache.store(t, parse.parse_tree(t))
        os.utime(treecache.entry_path(t), (1000 + i, 1000 + i))
    monkeypatch.setattr(treecache.os, "unlink", racing_unlink)
    treecache.store(texts[-1], parse.parse_tree(texts[-1]))
    assert failed and len(entries(cache)) == 2


def test_no_lark_to_be_found_turns_the_cache_off(cache, monkeypatch):
    monkeypatch.setattr(treecache, "find_spec", lambda name: None)  # (importlib.util.find_spec's answer)
    treecache._salt.cache_clear()
    assert treecache.entry_path("mf()") is None


def test_a_source_changed_after_its_digest_was_remembered_changes_the_key(cache, tmp_path, monkeypatch):
    # the sources' digest is remembered by their stat (kbt.cache.remembered_digest): an edit that keeps a
    # file's size and modification time still moves its change time, so the key changes
    from kbt import cache as kcache

    monkeypatch.setattr(kcache, "FRESH_NS", 0)
    package = Path(treecache.__file__).resolve().parent
    copy = tmp_path / "kbt"
    copy.mkdir()
    for name in treecache._SOURCES:
        (copy / name).write_bytes((package / name).read_bytes())
    (tmp_path / "grammars").mkdir()
    (tmp_path / "grammars" / "kbt.lark").write_bytes(treecache.grammar_path().read_bytes())
    monkeypatch.setattr(treecache, "__file__", str(copy / "treecache.py"))
    treecache._salt.cache_clear()
    before = treecache.entry_path("mf()")
    assert list((tmp_path / "cache" / "stamps").iterdir())  # remembered
    target = copy / "nodes.py"
    st = target.stat()
    data = target.read_bytes()
    target.write_bytes(data.replace(b"MAX_DEPTH = 200", b"MAX_DEPTH = 201"))
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert target.stat().st_size == st.st_size
    treecache._salt.cache_clear()
    assert treecache.entry_path("mf()") not in (before, None)
    target.write_bytes(data)
    treecache._salt.cache_clear()
    assert treecache.entry_path("mf()") == before


@pytest.mark.parametrize("text", _texts()[::3])
def test_an_entry_decodes_to_what_pickle_round_trips(cache, text):
    # the entries are marshal, not pickle (no _pickle to import at start-up): the oracle is pickle's copy
    tree = parse.parse_tree(text)
    want = dump(pickle.loads(pickle.dumps(tree, protocol=pickle.HIGHEST_PROTOCOL)))
    treecache.store(text, tree)
    got = treecache.load(text)
    assert got is not tree and got == tree and dump(got) == want


def test_values_keep_their_types_through_an_entry(cache):
    from kbt.nodes import Const, Entry, Fixed, Seq, Set, Status

    tree = Seq((Fixed(Status.SUCCESS), Set(1, -0.0), Set(2, 1e300), Set(3, True), Prob((0.25, 3), (Fixed(Status(0)),
               Fixed(Status.RUNNING)), tag=2**70)))
    assert Const(1.5) != Entry(1)
    treecache.store("x", tree)
    got = treecache.load("x")
    assert dump(got) == dump(tree)
    assert got.children[2].value == 1e300 and got.children[3].value is True
    assert str(got.children[1].value) == "-0.0" and got.children[4].tag == 2**70


def test_a_tree_marshal_cannot_hold_is_not_cached(cache):
    from kbt.nodes import Fixed, Seq

    odd = Seq([Fixed(0)])  # a list: not a tree's value
    treecache.store("y", odd)
    assert treecache.load("y") is None and entries(cache) == []


@pytest.mark.parametrize("text", _texts()[::2])
def test_an_entry_s_image_is_what_encode_makes_of_its_tree(cache, text):
    from kbt.encode import ImageError, encode, probm_offsets

    tree = parse.parse_tree(text)
    treecache.store(text, tree)
    got = treecache.load(text)
    try:
        want = (encode(tree), probm_offsets(tree))
    except ImageError:
        want = None
    assert treecache.image_of(got) == want
    assert treecache.image_of(tree) is None  # only the tree read from the entry, by identity


def test_the_core_gets_the_entry_s_image(cache, tmp_path, monkeypatch):
    from kbt import encode
    from kbt.sim import native

    path = tmp_path / "t.bt"
    path.write_text(TREES[0].read_text())
    first = read_tree(str(path))
    native._tree_image_of.cache_clear()
    fresh = native._tree_image(first)
    second = read_tree(str(path))  # from the cache: its image too
    assert treecache.image_of(second) is not None
    monkeypatch.setattr(encode, "encode", _no_parser)
    monkeypatch.setattr(encode, "probm_offsets", _no_parser)
    native._tree_image_of.cache_clear()
    cached = native._tree_image(second)
    assert (cached[0], list(cached[1]), cached[2:]) == (fresh[0], list(fresh[1]), fresh[2:])


@pytest.mark.parametrize("image", [b"x", (b"x",), (b"x", {1: 2}, 3), ("x", {}), (b"x", [1]), (b"x", {1: "2"}),
                                   (b"x", {1.0: 2}), [b"x", {}]])
def test_an_entry_with_a_malformed_image_is_parsed_again(cache, tmp_path, image):
    tree = tmp_path / "t.bt"
    tree.write_text("probm2(0.5, mf(), ml())\n")
    want = dump(read_tree(str(tree)))
    (entry,) = entries(cache)
    encoded, _ = marshal.loads(entry.read_bytes())
    entry.write_bytes(marshal.dumps((encoded, image)))
    assert treecache.load(tree.read_text()) is None
    assert dump(read_tree(str(tree))) == want
    assert treecache.image_of(treecache.load(tree.read_text())) is not None  # rewritten


@pytest.mark.parametrize("error", ["ImageError", "RuntimeError"])
def test_a_tree_without_an_image_is_cached_without_one(cache, monkeypatch, error):
    from kbt import encode

    def fail(tree):
        raise encode.ImageError("no image") if error == "ImageError" else RuntimeError("encode's own bug")

    monkeypatch.setattr(encode, "encode", fail)
    tree = parse.parse_tree("seqm2(mf(), ml())")
    treecache.store("seqm2(mf(), ml())", tree)
    got = treecache.load("seqm2(mf(), ml())")
    assert got == tree and treecache.image_of(got) is None

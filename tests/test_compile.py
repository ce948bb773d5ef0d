"""kbt compile: the memory image (encode/decode) and the C header it is written as.

The header's C validity and behaviour are proven with real compilers in
test_runtime.py; here: the image layout, round trips, the golden header,
the header comment's safety and the command line.
"""

from __future__ import annotations

import hashlib
import os
import random
import re
import struct
from pathlib import Path

import pytest
from click.testing import CliRunner

from kbt.cli import main
from kbt.compile import OverBudgetError, c_header, comment_safe, runtime_source, tree_hash
from kbt.encode import ImageError, decode, encode, offsets, probm_offsets, state, statuses
from kbt.errors import UsageError
from kbt.format import format_tree
from kbt.io import read_tree
from kbt.nodes import Prob, Seq, Set, tree_bytes, walk
from kbt.parse import parse_tree
from kbt.randtree import random_tree
from kbt.resources import Budget

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"
GOLDEN = ROOT / "tests" / "c" / "paper_fig5.h"


def f32le(x: float) -> str:
    return struct.pack("<f", x).hex()


# Hand-written images: type, status (03 = not yet ticked), payload.
LAYOUTS = [
    ("mf()", "0603"), ("ml()", "0703"), ("mr()", "0803"), ("successl()", "0403"), ("failurel()", "0503"),
    ("ifltvar(scratchpad, density)", "10030106"), ("ifgevar(delta_dist_nest, send_signal)", "14030902"),
    ("ifltcon(delta_dist_nest, -0.05853)", "110309" + f32le(-0.05853)),
    ("ifgecon(density, 0.5)", "150306" + f32le(0.5)),
    ("iflt(0.5, density)", "1203" + f32le(0.5) + "06"), ("ifge(-1, carrying_food)", "1603" + f32le(-1) + "05"),
    ("set(send_signal, 1)", "090302" + f32le(1.0)),
    # repeat: count, counter (0: idle), child ref
    ("repeat(5, mf())", "01030500" + "0600" + "0603"),
    ("successd(ml())", "0203" + "0400" + "0703"), ("failured(ml())", "0303" + "0400" + "0703"),
    # composites: 0x40/0x80/0xC0 | N, status, memory, [floats], child refs (LE offsets)
    ("seqm2(mf(), ml())", "420300" + "0700" + "0900" + "0603" + "0703"),
    ("selm3(mf(), ml(), mr())", "830300" + "0900" + "0b00" + "0d00" + "0603" + "0703" + "0803"),
    ("probm2(0.25, mf(), ml())", "c203ff" + f32le(0.25) + "0b00" + "0d00" + "0603" + "0703"),
]


@pytest.mark.parametrize("text,image", LAYOUTS, ids=[t for t, _ in LAYOUTS])
def test_image_layout(text, image):
    tree = parse_tree(text, "<test>")
    assert encode(tree).hex() == image
    assert decode(bytes.fromhex(image)) == tree


def test_decode_encode_round_trip_on_random_trees():
    rng = random.Random(31)
    for _ in range(4000):
        tree = random_tree(rng, max_depth=rng.randint(1, 7), max_arity=rng.choice((2, 3, 5, 8)))
        if tree_bytes(tree) > 0xFFFF:  # a few: past what 16-bit child refs address
            with pytest.raises(ImageError):
                encode(tree)
            continue
        image = encode(tree)
        assert len(image) == tree_bytes(tree) == offsets(tree)[-1] + len(encode(list(walk(tree))[-1]))
        back = decode(image)
        assert back == tree
        assert [n.tag for n in walk(back) if isinstance(n, Prob)] == [n.tag for n in walk(tree) if isinstance(n, Prob)]
        assert set(statuses(image)) == {3}
        assert state(image) == [-1 if isinstance(n, Prob) else 0 for n in walk(tree)]
        # probm streams: offset -> tag, each offset a probm's type byte
        for off in probm_offsets(tree):
            assert image[off] & 0xC0 == 0xC0
        assert sorted(probm_offsets(tree).values()) == list(range(len(probm_offsets(tree))))


def test_decode_rejects_every_non_image_with_one_error():
    rng = random.Random(32)
    rejected = 0
    for _ in range(3000):
        tree = random_tree(rng, max_depth=4, max_arity=4)
        image = bytearray(encode(tree))
        if rng.random() < 0.2:
            image = image[: rng.randrange(len(image))]  # truncated
        else:
            image[rng.randrange(len(image))] = rng.randrange(256)
        try:
            back = decode(bytes(image))
        except ImageError as err:
            assert str(err).startswith(("offset ", "empty image")), err
            rejected += 1
        else:
            assert len(encode(back)) == len(image)  # a tree again, of the same size
    assert rejected > 500
    with pytest.raises(ImageError):
        decode(b"")


def test_decode_refuses_nesting_it_cannot_follow():
    image = bytes.fromhex("02030400") * 300 + bytes.fromhex("0603")
    refs = bytearray(image)
    for i in range(300):  # point each successd at the next node
        struct.pack_into("<H", refs, 4 * i + 2, 4 * (i + 1))
    with pytest.raises(ImageError, match="deeper than"):
        decode(bytes(refs))


def test_huge_tree_has_no_image():
    tree = Seq(tuple(Seq(tuple(Set(1, 0.5) for _ in range(60))) for _ in range(130)))
    assert tree_bytes(tree) > 0xFFFF
    with pytest.raises(ImageError, match="at most 65535"):
        encode(tree)


# --------------------------------------------------------------------------
# The header


def test_golden_header_for_paper_fig5():
    header = c_header(read_tree(str(FIG5)), "trees/paper_fig5.bt")
    if os.environ.get("KBT_UPDATE_GOLDEN") == "1":
        GOLDEN.write_text(header, encoding="utf-8")
    assert header == GOLDEN.read_text(encoding="utf-8"), "regenerate with KBT_UPDATE_GOLDEN=1 and review"


def header_bytes(header: str) -> bytes:
    body = header[header.index("] = {") : header.index("};")]
    body = re.sub(r"/\*.*?\*/", "", body)
    return bytes(int(x, 16) for x in re.findall(r"0x([0-9a-f]{2})", body))


def test_header_holds_the_image_and_identifies_the_tree():
    rng = random.Random(33)
    for _ in range(200):
        tree = random_tree(rng, max_depth=5, max_arity=4)
        header = c_header(tree, "t.bt", name="my_tree", force=True)
        assert header_bytes(header) == encode(tree)
        assert f"#define MY_TREE_SIZE {tree_bytes(tree)}u" in header
        assert "static uint8_t my_tree[MY_TREE_SIZE]" in header
        canonical = re.search(r"^ \* canonical: (.*)$", header, re.MULTILINE)[1]
        assert parse_tree(canonical, "<header>") == tree
        assert tree_hash(tree) == hashlib.sha256((canonical + "\n").encode()).hexdigest()
        assert f"sha256:    {tree_hash(tree)}" in header
        assert format_tree(tree, compact=True) == canonical + "\n"


def test_header_comment_cannot_be_closed_by_its_contents():
    rng = random.Random(34)
    for _ in range(2000):
        s = "".join(rng.choice("*/ a\n\t\x00") for _ in range(rng.randint(0, 12)))
        safe = comment_safe(s)
        assert "*/" not in safe and "/*" not in safe and "\n" not in safe
    header = c_header(read_tree(str(FIG5)), "evil */ int x; /* name\n.bt")
    comment = header[: header.index("*/\n#ifndef")]
    assert "*/" not in comment[2:] and "/*" not in comment[2:]


def test_over_budget_is_refused_with_the_figures_unless_forced():
    tree = read_tree(str(FIG5))
    with pytest.raises(OverBudgetError) as err:
        c_header(tree, "fig5.bt", budget=Budget(tree_bytes=100))
    msg = str(err.value)
    assert err.value.exit_code == 1
    for text in ("fig5.bt", "tr_size 119 of 100 bytes", "tr_stack 96 of 500", "r_usage 1.190", "--force"):
        assert text in msg
    forced = c_header(tree, "fig5.bt", budget=Budget(tree_bytes=100), force=True)
    assert "over the kilobot's budget (compiled with --force)" in forced
    # exactly at the budget is not over
    c_header(tree, "fig5.bt", budget=Budget(tree_bytes=119))


@pytest.mark.parametrize("name", ["1abc", "a-b", "", "int", "bt_init", "bt_tick", "bt"])
def test_array_name_must_be_a_free_c_identifier(name):
    # "bt" would define BT_H? no: its macros BT_SIZE/BT_DEPTH are free, but bt.h defines nothing
    # named bt; only reject what collides.
    tree = read_tree(str(FIG5))
    if name == "bt":
        assert "static uint8_t bt[BT_SIZE]" in c_header(tree, "x", name=name)
        return
    with pytest.raises(UsageError):
        c_header(tree, "x", name=name)


# --------------------------------------------------------------------------
# The command


def run(*args: str, stdin: str | None = None):
    return CliRunner().invoke(main, ["compile", *args], input=stdin)


def test_compile_to_stdout_and_to_a_file(tmp_path):
    res = run(str(FIG5))
    assert res.exit_code == 0, res.stderr
    assert res.stdout == c_header(read_tree(str(FIG5)), str(FIG5))
    out = tmp_path / "bt_tree.h"
    res = run("-", "-o", str(out), "--name", "fig5", stdin=FIG5.read_text())
    assert res.exit_code == 0 and res.stdout == ""
    text = out.read_text()
    assert "source:    <stdin>" in text and "static uint8_t fig5[FIG5_SIZE]" in text
    assert [p.name for p in tmp_path.iterdir()] == ["bt_tree.h"]  # no temporary left behind


def test_compile_refusal_exits_1_and_writes_nothing(tmp_path):
    out = tmp_path / "t.h"
    res = run(str(FIG5), "--tree-budget", "100", "-o", str(out))
    assert res.exit_code == 1 and "r_usage 1.190" in res.stderr and not out.exists()
    res = run(str(FIG5), "--tree-budget", "100", "-o", str(out), "--force")
    assert res.exit_code == 0 and out.exists()


def test_compile_bad_input_exits_2(tmp_path):
    bad = tmp_path / "bad.bt"
    bad.write_text("seqm2(mf(), nope())\n")
    res = run(str(bad))
    assert res.exit_code == 2 and f"{bad}:1:13:" in res.stderr and "Traceback" not in res.stderr
    assert run().exit_code == 2
    assert run(str(FIG5), "--name", "9lives").exit_code == 2
    for where in (tmp_path, tmp_path / "no" / "such" / "dir.h"):
        res = run(str(FIG5), "-o", str(where))
        assert res.exit_code == 2 and str(where) in res.stderr and "Traceback" not in res.stderr


def test_compile_runtime_writes_the_packaged_runtime(tmp_path):
    res = run("--runtime", str(tmp_path / "fw"))
    assert res.exit_code == 0, res.stderr
    for name in ("bt.h", "bt.c"):
        assert (tmp_path / "fw" / name).read_text() == runtime_source(name)
    # together with a tree
    res = run(str(FIG5), "--runtime", str(tmp_path / "fw2"), "-o", str(tmp_path / "fw2" / "bt_tree.h"))
    assert res.exit_code == 0 and sorted(p.name for p in (tmp_path / "fw2").iterdir()) == ["bt.c", "bt.h", "bt_tree.h"]
    (tmp_path / "file").write_text("")
    assert run("--runtime", str(tmp_path / "file")).exit_code == 2


def test_state_reads_each_nodes_memory_from_a_ticked_image():
    """kbt.encode.state against the interpreter's memory after real ticks, and
    on hand-set memory bytes (found by mutation testing: state() was only
    reached through the C runtime's tests)."""
    from kbt.encode import ImageError, encode, offsets, state
    from kbt.interp import Interpreter
    from kbt.nodes import N_ENTRIES
    from kbt.parse import parse_tree

    tree = parse_tree("seqm3(probm2(0.5, mf(), ml()), repeat(3, mr()), selm2(failurel(), mf()))")
    image = bytearray(encode(tree))
    assert state(bytes(image)) == Interpreter(tree).memory == [0, -1, 0, 0, 0, 0, 0, 0, 0]
    offs = offsets(tree)
    image[offs[0] + 2] = 1  # seqm resumes at child 1
    image[offs[1] + 2] = 1  # probm running child 1
    image[offs[4] + 3] = 2  # repeat: 2 successes to go
    image[offs[6] + 2] = 1  # selm resumes at child 1
    assert state(bytes(image)) == [1, 1, 0, 0, 2, 0, 1, 0, 0]
    interp = Interpreter(tree)
    interp.tick([0.0] * N_ENTRIES, lambda key: 0.75)  # probm -> ml, then the repeat's mr() is a second move
    assert interp.memory[:2] == [1, -1] and interp.memory[4] == 3
    for bad, where in ((bytes(image[:-1]), offs[-1]), (bytes(image[: offs[3]]) + b"\xee" + bytes(image[offs[3] + 1:]),
                                                          offs[3])):
        with pytest.raises(ImageError, match=rf"^offset {where}: no node of type 0x[0-9a-f]{{2}} fits here"):
            state(bad)

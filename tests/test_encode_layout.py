"""kbt.encode against an independent oracle of the image layout.

The oracle below writes each node's bytes from the layout in encode's
docstring and test_compile.py's hand-written images (type byte, status 03,
payload; child refs 16-bit little-endian offsets; floats 32-bit LE), with its
own recursion and its own size table, not kbt's node table.  encode, decode,
offsets, probm_offsets, node_size, state and statuses must agree with it on
every node kind, on random trees, on hand-set state bytes and at the format's
limits; every refusal is checked word for word.
"""

from __future__ import annotations

import math
import random
import re
import struct

import pytest

from kbt import encode as enc
from kbt.encode import ImageError, decode, encode, node_size, offsets, probm_offsets, state, statuses
from kbt.nodes import (
    Compare,
    Const,
    Decorator,
    Entry,
    Fixed,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    tag_probms,
)
from kbt.nodes import f32 as to_f32
from kbt.parse import MAX_DEPTH
from kbt.randtree import random_tree

MOVE = {3: 0x06, 1: 0x07, 2: 0x08}  # mf, ml, mr by motor code (REFERENCE: MOTOR_FORWARD 3, LEFT 1, RIGHT 2)


def f32(x: float) -> bytes:
    return struct.pack("<f", x)


def ref(x: int) -> bytes:
    return bytes((x & 0xFF, x >> 8))


def own_size(n: Node) -> int:
    if isinstance(n, (Seq, Sel)):
        return 3 + 2 * len(n.children)
    if isinstance(n, Prob):
        return 3 + 4 * (len(n.children) - 1) + 2 * len(n.children)
    if isinstance(n, Repeat):
        return 6
    if isinstance(n, Decorator):
        return 4
    if isinstance(n, Set):
        return 7
    if isinstance(n, Compare):
        return 2 + sum(1 if isinstance(o, Entry) else 4 for o in (n.left, n.right))
    return 2


def oracle(n: Node, at: int = 0, where: list | None = None) -> bytes:
    """The image of `n` placed at offset `at`; `where` collects (offset, node) in pre-order."""
    if where is not None:
        where.append((at, n))
    kids, pos = [], at + own_size(n)
    for c in n.children:
        kids.append((pos, oracle(c, pos, where)))
        pos += len(kids[-1][1])
    refs = b"".join(ref(p) for p, _ in kids)
    below = b"".join(b for _, b in kids)
    if isinstance(n, Seq):
        head = bytes((0x40 + len(n.children), 3, 0)) + refs
    elif isinstance(n, Sel):
        head = bytes((0x80 + len(n.children), 3, 0)) + refs
    elif isinstance(n, Prob):
        head = bytes((0xC0 + len(n.children), 3, 0xFF)) + b"".join(f32(p) for p in n.probs) + refs
    elif isinstance(n, Repeat):
        head = bytes((0x01, 3, n.count, 0)) + refs
    elif isinstance(n, Decorator):
        head = bytes((0x02 if n.result == Status.SUCCESS else 0x03, 3)) + refs
    elif isinstance(n, Fixed):
        head = bytes((0x04 if n.result == Status.SUCCESS else 0x05, 3))
    elif isinstance(n, Move):
        head = bytes((MOVE[n.motor], 3))
    elif isinstance(n, Set):
        head = bytes((0x09, 3, n.entry)) + f32(n.value)
    else:
        assert isinstance(n, Compare)
        code = (0x10 if n.op == "lt" else 0x14) + 2 * isinstance(n.left, Const) + isinstance(n.right, Const)
        ops = b"".join(f32(o.value) if isinstance(o, Const) else bytes((o.index,)) for o in (n.left, n.right))
        head = bytes((code, 3)) + ops
    assert len(head) == own_size(n)
    return head + below


M, L, R = Move(3), Move(1), Move(2)
EVERY_KIND = tag_probms(Seq((
    Sel((M, L, R)),
    Prob((0.25, 1.5, 0.0), (Fixed(Status.SUCCESS), Fixed(Status.FAILURE), Set(1, -0.5), Set(2, to_f32(3e38)))),
    Repeat(7, Decorator(Status.FAILURE, Compare("lt", Entry(1), Entry(9)))),
    Decorator(Status.SUCCESS, Repeat(255, Compare("ge", Entry(6), Const(0.5)))),
    Compare("lt", Const(-1.0), Entry(5)), Compare("ge", Const(2.0), Const(-2.0)),
    Compare("ge", Entry(3), Entry(4)), Compare("lt", Entry(7), Const(to_f32(1e-8))), Compare("ge", Const(to_f32(0.1)), Entry(8)),
    Prob((0.5,), (Seq((M, M)), Sel((L, R)))),
)))


def trees(seed: int, count: int):
    rng = random.Random(seed)
    yield EVERY_KIND
    for _ in range(count):
        yield random_tree(rng, max_depth=rng.randint(1, 6), max_arity=rng.choice((2, 3, 5, 9)))


def test_encode_is_the_oracles_image_and_decode_inverts_it():
    for tree in trees(61, 400):
        where: list = []
        image = oracle(tree, 0, where)
        assert encode(tree) == image
        assert offsets(tree) == [off for off, _ in where]
        back = decode(image)
        assert back == tree
        assert [n.tag for n in _walk(back) if isinstance(n, Prob)] == list(range(sum(isinstance(n, Prob) for _, n in where)))
        # a probm's key: its tag (the parser and randtree tag in pre-order)
        assert probm_offsets(tree) == {off: n.tag for off, n in where if isinstance(n, Prob)}
        assert [node_size(image, off) for off, _ in where] == [own_size(n) for _, n in where]
        assert statuses(image) == [3] * len(where)


def test_probm_keys_are_the_tags_whatever_their_order_else_the_preorder_ordinal():
    untagged = Seq((Prob((0.5,), (M, Prob((1.0,), (L, R)))), Prob((0.5, 0.5), (M, L, R))))
    where: list = []
    oracle(untagged, 0, where)
    at = [off for off, n in where if isinstance(n, Prob)]
    assert [n.tag for _, n in where if isinstance(n, Prob)] == [None, None, None]
    assert probm_offsets(untagged) == {at[0]: 0, at[1]: 1, at[2]: 2}
    # tags out of pre-order (a rewrite keeps a node's stream): the tag wins
    swapped = Seq((Prob((0.5,), (M, Prob((1.0,), (L, R), tag=0)), tag=7), Prob((0.5, 0.5), (M, L, R), tag=3)))
    assert probm_offsets(swapped) == {at[0]: 7, at[1]: 0, at[2]: 3}
    # an untagged node among tagged ones: its ordinal among the probm nodes so far
    mixed = Seq((Prob((0.5,), (M, Prob((1.0,), (L, R))), tag=5), Prob((0.5, 0.5), (M, L, R), tag=9)))
    assert probm_offsets(mixed) == {at[0]: 5, at[1]: 1, at[2]: 9}
    assert probm_offsets(Seq((M, L))) == {}
    assert decode(encode(swapped)) == tag_probms(swapped)
    assert [n.tag for n in _walk(decode(encode(swapped))) if isinstance(n, Prob)] == [0, 1, 2]


def _walk(n):
    yield n
    for c in n.children:
        yield from _walk(c)


def oracle_size(t: int) -> int:
    """bt_node_size from the layout table, for any type byte (0: not a node)."""
    kind, k = t >> 6, t & 0x3F
    if kind in (1, 2):
        return 3 + 2 * k if k >= 2 else 0
    if kind == 3:
        return 3 + 6 * k - 4 if k >= 2 else 0
    sizes = {0x01: 6, 0x02: 4, 0x03: 4, 0x04: 2, 0x05: 2, 0x06: 2, 0x07: 2, 0x08: 2, 0x09: 7,
             0x10: 4, 0x11: 7, 0x12: 7, 0x13: 10, 0x14: 4, 0x15: 7, 0x16: 7, 0x17: 10}
    return sizes.get(t, 0)


@pytest.mark.parametrize("t", range(256))
def test_node_size_of_every_type_byte(t):
    assert node_size(bytes((t, 3)), 0) == oracle_size(t)
    assert node_size(bytes((0x06, 3, t, 3)), 2) == oracle_size(t)  # read at its offset


def test_state_and_statuses_read_each_nodes_bytes():
    """Random memory and status bytes written where the layout puts them, read back per node."""
    rng = random.Random(62)
    for tree in trees(63, 150):
        where: list = []
        image = bytearray(oracle(tree, 0, where))
        want_state, want_status = [], []
        for off, n in where:
            s = rng.randrange(256)
            image[off + 1] = s
            want_status.append(s)
            if isinstance(n, (Seq, Sel)):
                image[off + 2] = m = rng.randrange(len(n.children))
                want_state.append(m)
            elif isinstance(n, Prob):
                m = rng.choice((0xFF, rng.randrange(len(n.children))))
                image[off + 2] = m
                want_state.append(-1 if m == 0xFF else m)
            elif isinstance(n, Repeat):
                image[off + 3] = m = rng.randrange(256)
                want_state.append(m)
            else:
                want_state.append(0)
        assert state(bytes(image)) == want_state
        assert statuses(bytes(image)) == want_status
        if rng.random() < 0.3:
            assert decode(bytes(image)) == tree  # state bytes are ignored


def test_state_of_a_leaf_with_a_payload_is_zero():
    # set, comparisons, decorators have payload bytes where composites keep memory: not memory
    for leaf in (Set(1, 2.0), Compare("lt", Entry(6), Entry(6)), Compare("ge", Entry(1), Const(7.0)),
                 Decorator(Status.SUCCESS, M), Repeat(4, M), Seq((M, L)), Prob((0.5,), (M, L))):
        image = encode(leaf)
        assert state(image)[0] == {Repeat: 0, Prob: -1}.get(type(leaf), 0)
    assert state(bytes((0x06, 0x01))) == [0] and statuses(bytes((0x06, 0x01))) == [1]


# --------------------------------------------------------------------------
# Limits and refusals, word for word


def tree_of_bytes(n: int) -> Node:
    """A valid tree of exactly n bytes: three levels of seqm over mf / ifltvar / set leaves."""
    for leaves in range(n // 4, 1, -1):
        g1 = math.ceil(leaves / 60)
        g2 = math.ceil(g1 / 60)
        if g2 < 2 or leaves < 2 * g1 or g1 < 2 * g2:
            continue
        base = 4 * leaves + 5 * (g1 + g2) + 3  # each leaf mf + its ref; each seqm 3 + its ref
        rest = n - base
        if rest < 0:
            continue
        sets, rest = divmod(rest, 5)
        if rest % 2 or sets + rest // 2 > leaves:
            continue
        kinds = [Set(1, 0.5)] * sets + [Compare("lt", Entry(1), Entry(2))] * (rest // 2)
        kinds += [M] * (leaves - len(kinds))
        groups = [Seq(tuple(kinds[i::g1])) for i in range(g1)]
        return Seq(tuple(Seq(tuple(groups[i::g2])) for i in range(g2)))
    raise AssertionError(n)


def test_the_largest_image_is_65535_bytes():
    tree = tree_of_bytes(65535)
    image = encode(tree)
    assert len(image) == 65535 and image == oracle(tree)
    assert decode(image) == tree
    assert len(encode(tree_of_bytes(65534))) == 65534
    with pytest.raises(ImageError) as info:
        encode(tree_of_bytes(65536))
    assert str(info.value) == "tree is 65536 bytes: the image format addresses at most 65535"
    with pytest.raises(ImageError) as info:
        decode(image + b"\x06")
    assert str(info.value) == "image of 65536 bytes: the format addresses at most 65535"


def plain_id(text: str) -> str:
    """A plain test id (mutmut passes ids back to pytest: no quotes, no brackets)."""
    return re.sub(r"[^A-Za-z0-9(),.+-]+", "_", text)[:50]


def bad_image(data: bytes) -> str:
    with pytest.raises(ImageError) as info:
        decode(data)
    return str(info.value)


def chain(levels: int) -> bytes:
    """successd(successd(...(mf()))): `levels` nodes, the innermost mf."""
    return b"".join(bytes((0x02, 3)) + ref(4 * (i + 1)) for i in range(levels - 1)) + bytes((0x06, 3))


SEQ2 = oracle(Seq((M, L)))  # 42 03 00 0700 0900 0603 0703
DECODE_REFUSALS = [
    (b"", "empty image"),
    (SEQ2 + b"\x06\x03", "offset 11: 2 bytes after the root's subtree"),
    (SEQ2[:9], "offset 9: image ends where a node should start"),
    (SEQ2[:7], "offset 7: image ends where a node should start"),
    (SEQ2[:10], "offset 9: node of 2 bytes runs past the end of the image"),
    (SEQ2[:6], "offset 0: node of 7 bytes runs past the end of the image"),
    (bytes((0x00, 3)), "offset 0: unknown type byte 0x00"),
    (SEQ2[:7] + bytes((0x41, 3, 0, 9, 0)) + SEQ2[9:], "offset 7: unknown type byte 0x41"),
    (SEQ2[:3] + ref(9) + SEQ2[5:], "offset 0: child 0 refers to offset 9, expected 7 (pre-order)"),
    (SEQ2[:5] + ref(7) + SEQ2[7:], "offset 0: child 1 refers to offset 7, expected 9 (pre-order)"),
    (bytes((0x01, 3, 0, 0)) + ref(6) + bytes((0x06, 3)), "offset 0: repeat count 0"),
    (bytes((0x09, 3, 3)) + f32(1.0), "offset 0: set writes entry 3, not scratchpad (1) or send_signal (2)"),
    (bytes((0x09, 3, 0)) + f32(1.0), "offset 0: set writes entry 0, not scratchpad (1) or send_signal (2)"),
    (bytes((0x10, 3, 10, 1)), "offset 0: comparison reads entry 10, there are 10"),
    (bytes((0x14, 3, 1, 255)), "offset 0: comparison reads entry 255, there are 10"),
    (bytes((0x12, 3)) + f32(1.0) + bytes((10,)), "offset 0: comparison reads entry 10, there are 10"),
    (chain(MAX_DEPTH + 1), f"offset {4 * MAX_DEPTH}: tree nested deeper than {MAX_DEPTH} levels"),
]


@pytest.mark.parametrize("data, message", DECODE_REFUSALS, ids=[plain_id(m) for _, m in DECODE_REFUSALS])
def test_decode_refusals(data, message):
    assert bad_image(data) == message


DECODE_ACCEPTS = [
    (chain(MAX_DEPTH), None),
    (bytes((0x09, 3, 1)) + f32(1.0), Set(1, 1.0)),
    (bytes((0x09, 3, 2)) + f32(-2.0), Set(2, -2.0)),
    (bytes((0x10, 3, 9, 0)), Compare("lt", Entry(9), Entry(0))),  # entry 0 decodes (the runtime reads it)
    (bytes((0x13, 3)) + f32(1.0) + f32(2.0), Compare("lt", Const(1.0), Const(2.0))),
    (bytes((0x17, 3)) + f32(1.0) + f32(2.0), Compare("ge", Const(1.0), Const(2.0))),
    (bytes((0x15, 3, 4)) + f32(2.0), Compare("ge", Entry(4), Const(2.0))),
    (bytes((0x01, 3, 1, 0)) + ref(6) + bytes((0x06, 3)), Repeat(1, M)),
    (bytes((0x01, 3, 255, 0)) + ref(6) + bytes((0x04, 3)), Repeat(255, Fixed(Status.SUCCESS))),
    (bytes((0x03, 3)) + ref(4) + bytes((0x05, 3)), Decorator(Status.FAILURE, Fixed(Status.FAILURE))),
    (bytes((0xC3, 3, 0xFF)) + f32(0.5) + f32(2.0) + ref(17) + ref(19) + ref(21) + oracle(M) + oracle(L) + oracle(R),
     Prob((0.5, 2.0), (M, L, R))),
]


@pytest.mark.parametrize("data, tree", DECODE_ACCEPTS, ids=[d.hex()[:30] for d, _ in DECODE_ACCEPTS])
def test_decode_accepts(data, tree):
    got = decode(data)
    if tree is not None:
        assert got == tree
    assert encode(got) == data


ENCODE_REFUSALS = [
    (Seq((M,)), "seqm1: a composite needs 2..63 children"),
    (Sel((M,) * 64), "selm64: a composite needs 2..63 children"),
    (Prob((0.5,), (M,)), "probm1: a composite needs 2..63 children"),
    (Prob((), (M, L)), "probm2 needs 1 probabilities"),
    (Prob((0.5, 0.5), (M, L)), "probm2 needs 1 probabilities"),
    (Repeat(0, M), "repeat count 0 does not fit a byte (1..255)"),
    (Repeat(256, M), "repeat count 256 does not fit a byte (1..255)"),
    (Set(1, 1e39), "constant 1e+39 is out of single-precision range"),
    (Compare("lt", Entry(10), Entry(1)), "blackboard entry 10 does not exist"),
    (Compare("lt", Entry(1), Entry(-1)), "blackboard entry -1 does not exist"),
    (Compare("ge", Const(-1e39), Entry(1)), "constant -1e+39 is out of single-precision range"),
    (Set(10, 1.0), "blackboard entry 10 does not exist"),
]


@pytest.mark.parametrize("tree, message", ENCODE_REFUSALS, ids=[plain_id(m) for _, m in ENCODE_REFUSALS])
def test_encode_refusals(tree, message):
    with pytest.raises(ImageError) as info:
        encode(Seq((M, tree)))
    assert str(info.value) == message


def test_encode_accepts_the_edges_of_each_field():
    for tree in (Seq((M,) * 63), Prob((0.0,) * 62, (M,) * 63), Repeat(255, M), Repeat(1, M), Set(1, 3.4e38),
                 Compare("lt", Entry(9), Entry(0)), Compare("ge", Const(float("inf")), Entry(1))):
        assert encode(tree) == oracle(tree)
    assert enc.type_byte(Seq((M,) * 63)) == 0x7F and enc.type_byte(Prob((0.5,), (M, L))) == 0xC2

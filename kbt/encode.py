"""The tree's memory image on the kilobot: encode, decode, and read its state.

The image is what the C runtime (`kbt/runtime/bt.c`) ticks in place: the
nodes in pre-order, each

    type byte | status byte | payload

with exactly the bytes REFERENCE section 6 gives, so `len(encode(t)) ==
kbt.nodes.tree_bytes(t)`.  Type bytes are the node table's codes (`SPECS`,
composites `code | N`, comparisons `compare_code`).  Payloads, in order:

    seqmN, selmN   memory (resume index), N child refs
    probmN         memory (running child, 0xFF none), N-1 floats, N child refs
    repeat         count I, memory (successes to go, 0 idle), child ref
    successd/ed    child ref
    set            entry, float
    comparisons    left operand, right operand (entry: 1 byte, constant: float)

Child refs are 16-bit little-endian byte offsets into the image, floats
32-bit little-endian IEEE-754.  A fresh image has every status byte
`STATUS_IDLE` and every memory byte in its reset value, exactly what
`bt_init` writes.
"""

from __future__ import annotations

import struct

from .errors import KbtError
from .nodes import (
    CHILD_BYTES,
    MAX_ARITY,
    MAX_DEPTH,
    MOTOR_FORWARD,
    MOTOR_LEFT,
    MOTOR_RIGHT,
    N_ENTRIES,
    SPEC_BY_NAME,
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
    compare_code,
    node_name,
    spec_of,
    tag_probms,
    walk,
)

STATUS_IDLE = 3  # status byte of a node not ticked since reset (bt.h BT_IDLE)
NO_CHILD = 0xFF  # probm memory byte: no child running
MAX_IMAGE = 0xFFFF  # child refs are 16-bit offsets; bt_init takes a uint16_t size

KIND_MASK, ARITY_MASK = 0xC0, 0x3F
SEQM, SELM, PROBM = (SPEC_BY_NAME[n].code for n in ("seqm", "selm", "probm"))
REPEAT, SUCCESSD, FAILURED = (SPEC_BY_NAME[n].code for n in ("repeat", "successd", "failured"))
SUCCESSL, FAILUREL = SPEC_BY_NAME["successl"].code, SPEC_BY_NAME["failurel"].code
SET = SPEC_BY_NAME["set"].code
IFLT, IFGE = SPEC_BY_NAME["ifltvar"].code, SPEC_BY_NAME["ifgevar"].code
LEFT_CONST, RIGHT_CONST = 0x02, 0x01
MOVE_CODES = {MOTOR_FORWARD: SPEC_BY_NAME["mf"].code, MOTOR_LEFT: SPEC_BY_NAME["ml"].code,
              MOTOR_RIGHT: SPEC_BY_NAME["mr"].code}
MOTOR_OF_CODE = {c: m for m, c in MOVE_CODES.items()}

_F32 = struct.Struct("<f")
_U16 = struct.Struct("<H")


class ImageError(KbtError):
    """A tree that has no image (too large), or bytes that are not one."""


def type_byte(node: Node) -> int:
    """The node's type byte in the image."""
    if isinstance(node, Compare):
        return compare_code(node)
    code = spec_of(node).code
    if isinstance(node, (Seq, Sel, Prob)):
        if not 2 <= len(node.children) <= MAX_ARITY:
            raise ImageError(f"{node_name(node)}: a composite needs 2..{MAX_ARITY} children")
        return code | len(node.children)
    return code


def offsets(tree: Node) -> list[int]:
    """Byte offset of every node in the image, pre-order (as `walk`)."""
    out, at = [], 0
    for n in walk(tree):
        out.append(at)
        at += spec_of(n).size(n)
    return out


def probm_offsets(tree: Node) -> dict[int, int]:
    """Offset of each probm node -> its draw key (`Prob.tag`, else pre-order ordinal).

    The C runtime's draw hook receives the offset; this is the same key the
    reference interpreter passes to `draw`.
    """
    out: dict[int, int] = {}
    for off, n in zip(offsets(tree), walk(tree)):
        if isinstance(n, Prob):
            out[off] = n.tag if n.tag is not None else len(out)
    return out


def _f32_bytes(x: float) -> bytes:
    try:
        return _F32.pack(x)
    except OverflowError:
        raise ImageError(f"constant {x!r} is out of single-precision range") from None


def _operand(o: Entry | Const) -> bytes:
    if isinstance(o, Const):
        return _f32_bytes(o.value)
    if not 0 <= o.index < N_ENTRIES:
        raise ImageError(f"blackboard entry {o.index} does not exist")
    return bytes((o.index,))


def encode(tree: Node) -> bytes:
    """The fresh memory image of `tree` (state reset, as bt_init leaves it)."""
    nodes = list(walk(tree))
    at = offsets(tree)
    total = at[-1] + spec_of(nodes[-1]).size(nodes[-1])
    if total > MAX_IMAGE:
        raise ImageError(f"tree is {total} bytes: the image format addresses at most {MAX_IMAGE}")
    out = bytearray()
    # Children are addressed by where they sit; equal subtrees in two places
    # may be one Python object, so go by pre-order position, not identity.
    child_at = _child_offsets(tree, at)
    for i, n in enumerate(nodes):
        out += bytes((type_byte(n), STATUS_IDLE))
        refs = b"".join(_U16.pack(o) for o in child_at[i])
        match n:
            case Seq() | Sel():
                out += b"\x00" + refs
            case Prob(probs=probs):
                if len(probs) != len(n.children) - 1:
                    raise ImageError(f"{node_name(n)} needs {len(n.children) - 1} probabilities")
                out += bytes((NO_CHILD,)) + b"".join(_f32_bytes(p) for p in probs) + refs
            case Repeat(count=c):
                if not 1 <= c <= 255:
                    raise ImageError(f"repeat count {c} does not fit a byte (1..255)")
                out += bytes((c, 0)) + refs
            case Decorator():
                out += refs
            case Set(entry=w, value=k):
                out += _operand(Entry(w)) + _f32_bytes(k)
            case Compare(left=a, right=b):
                out += _operand(a) + _operand(b)
            case Fixed() | Move():
                pass
            # (anything else has no node-table row: offsets() refused it above)
        if len(out) != at[i] + spec_of(n).size(n):  # the node table is the size model
            raise AssertionError(f"{node_name(n)}: encoded size disagrees with the node table")
    return bytes(out)


def _child_offsets(tree: Node, at: list[int]) -> list[tuple[int, ...]]:
    """For each pre-order position, the offsets of its children."""
    kids: list[tuple[int, ...]] = []
    counter = 0

    def visit(n: Node) -> None:
        nonlocal counter
        me = counter
        counter += 1
        kids.append(())
        mine = []
        for c in n.children:
            mine.append(at[counter])
            visit(c)
        kids[me] = tuple(mine)

    visit(tree)  # the parser limits depth to 200: well inside Python's recursion limit
    return kids


# --------------------------------------------------------------------------
# Decoding


def node_size(data: bytes, off: int) -> int:
    """Bytes of the node at `off` from its type byte (0: unknown type); as bt_node_size."""
    t = data[off]
    k = t & ARITY_MASK
    kind = t & KIND_MASK
    if kind in (SEQM, SELM):
        return 3 + CHILD_BYTES * k if k >= 2 else 0
    if kind == PROBM:
        return 3 + 4 * (k - 1) + CHILD_BYTES * k if k >= 2 else 0
    if t == REPEAT:
        return 6
    if t in (SUCCESSD, FAILURED):
        return 4
    if SUCCESSL <= t <= max(MOVE_CODES.values()):
        return 2
    if t == SET:
        return 7
    if IFLT <= t <= IFGE | LEFT_CONST | RIGHT_CONST:
        return 2 + (4 if t & LEFT_CONST else 1) + (4 if t & RIGHT_CONST else 1)
    return 0


def decode(data: bytes) -> Node:
    """The tree in an image (fresh or ticked; state bytes are ignored).

    Checks what `bt_init` checks: the nodes tile the bytes exactly, form one
    tree in pre-order, and every child ref points where its child starts.
    Probm nodes are tagged in pre-order, as the parser tags them.
    """
    data = bytes(data)
    if not data:
        raise ImageError("empty image")
    if len(data) > MAX_IMAGE:
        raise ImageError(f"image of {len(data)} bytes: the format addresses at most {MAX_IMAGE}")
    tree, end = _decode_at(data, 0, 1)
    if end != len(data):
        raise ImageError(f"offset {end}: {len(data) - end} bytes after the root's subtree")
    return tag_probms(tree)


def _bad(off: int, why: str) -> ImageError:
    return ImageError(f"offset {off}: {why}")


def _decode_at(data: bytes, off: int, level: int) -> tuple[Node, int]:
    """(node at off, offset just past its subtree)."""
    if level > MAX_DEPTH:
        raise _bad(off, f"tree nested deeper than {MAX_DEPTH} levels")
    if off >= len(data):
        raise _bad(off, "image ends where a node should start")
    t = data[off]
    size = node_size(data, off)
    if size == 0:
        raise _bad(off, f"unknown type byte 0x{t:02x}")
    if off + size > len(data):
        raise _bad(off, f"node of {size} bytes runs past the end of the image")
    body = data[off : off + size]

    def children(first_ref: int, n: int) -> tuple[tuple[Node, ...], int]:
        kids, at = [], off + size
        for k in range(n):
            (ref,) = _U16.unpack_from(body, first_ref + 2 * k)
            if ref != at:
                raise _bad(off, f"child {k} refers to offset {ref}, expected {at} (pre-order)")
            child, at = _decode_at(data, at, level + 1)
            kids.append(child)
        return tuple(kids), at

    kind, k = t & KIND_MASK, t & ARITY_MASK
    if kind in (SEQM, SELM):
        kids, end = children(3, k)
        return (Seq if kind == SEQM else Sel)(kids), end
    if kind == PROBM:
        probs = tuple(_F32.unpack_from(body, 3 + 4 * i)[0] for i in range(k - 1))
        kids, end = children(3 + 4 * (k - 1), k)
        return Prob(probs, kids), end
    if t == REPEAT:
        if body[2] == 0:
            raise _bad(off, "repeat count 0")
        (child,), end = children(4, 1)
        return Repeat(body[2], child), end
    if t in (SUCCESSD, FAILURED):
        (child,), end = children(2, 1)
        return Decorator(Status.SUCCESS if t == SUCCESSD else Status.FAILURE, child), end
    end = off + size
    if t in (SUCCESSL, FAILUREL):
        return Fixed(Status.SUCCESS if t == SUCCESSL else Status.FAILURE), end
    if t in MOTOR_OF_CODE:
        return Move(MOTOR_OF_CODE[t]), end
    if t == SET:
        if body[2] not in (1, 2):
            raise _bad(off, f"set writes entry {body[2]}, not scratchpad (1) or send_signal (2)")
        return Set(body[2], _F32.unpack_from(body, 3)[0]), end
    # comparisons
    at = 2
    operands = []
    for is_const in (t & LEFT_CONST, t & RIGHT_CONST):
        if is_const:
            operands.append(Const(_F32.unpack_from(body, at)[0]))
            at += 4
        else:
            if body[at] >= N_ENTRIES:
                raise _bad(off, f"comparison reads entry {body[at]}, there are {N_ENTRIES}")
            operands.append(Entry(body[at]))
            at += 1
    return Compare("ge" if (t & ~(LEFT_CONST | RIGHT_CONST)) == IFGE else "lt", *operands), end


def _node_offsets(data: bytes):
    off = 0
    while off < len(data):
        size = node_size(data, off)
        if size == 0 or off + size > len(data):
            raise _bad(off, f"no node of type 0x{data[off]:02x} fits here")
        yield off
        off += size


def state(data: bytes) -> list[int]:
    """Each node's memory in a (ticked) image, pre-order, in the reference
    interpreter's convention (`Interpreter.memory`): seqm/selm the resume
    index, probm the running child or -1, repeat the successes to go, 0
    for the others."""
    out = []
    for off in _node_offsets(data):
        t = data[off]
        if t & KIND_MASK == PROBM:
            out.append(-1 if data[off + 2] == NO_CHILD else data[off + 2])
        elif t & KIND_MASK:
            out.append(data[off + 2])
        elif t == REPEAT:
            out.append(data[off + 3])
        else:
            out.append(0)
    return out


def statuses(data: bytes) -> list[int]:
    """Each node's status byte, pre-order (`STATUS_IDLE` if not ticked since reset)."""
    return [data[off + 1] for off in _node_offsets(data)]

"""kbt trees <-> BehaviorTree.CPP 4 XML and a JSON form.

The mapping preserves what a tree does, tick for tick (INTEROP.md):

    kbt                 BehaviorTree.CPP 4
    seqmN               Sequence          (resumes at a RUNNING child, restarts after FAILURE)
    selmN               Fallback          (the same with SUCCESS)
    successd/failured   ForceSuccess / ForceFailure
    successl/failurel   AlwaysSuccess / AlwaysFailure
    iflt(a, b)          ScriptCondition code="a < b"     (entries are blackboard keys)
    ifge(a, b)          ScriptCondition code="a >= b"
    set(w, k)           Script code="w := k"
    mf / ml / mr        MoveForward / TurnLeft / TurnRight   (custom actions)
    repeat(n, c)        KbtRepeat count="n"                  (custom decorator)
    probmN(p.., c..)    KbtProbm probs="p0;p1;..."           (custom control)

BT.CPP's own `SequenceWithMemory` (no restart after FAILURE) and `Repeat` (all
repetitions within one tick) are not kbt's nodes and are refused on import, as
is anything else with no kbt equivalent: each refusal is a located error.
Constants in scripts are written as the exact double value of their single
precision number, so BT.CPP's double comparisons decide exactly as kbt does.

The JSON form (`kbt-tree-1`) is documented in the README and in `to_json`.
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
import re
from dataclasses import dataclass, field
from xml.parsers import expat
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from .errors import Problem, TreeError
from .format import format_number
from .nodes import (
    ENTRY_BY_NAME,
    MOTOR_FORWARD,
    MOTOR_LEFT,
    MOTOR_RIGHT,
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
    entry_name,
    f32,
    tag_probms,
)
from .parse import MAX_DEPTH, check_arity, check_const, check_count, check_prob, check_read, check_write

JSON_FORMAT = "kbt-tree-1"
MAIN_TREE = "MainTree"
MOVE_IDS = {MOTOR_FORWARD: "MoveForward", MOTOR_LEFT: "TurnLeft", MOTOR_RIGHT: "TurnRight"}
MOVE_BY_ID = {v: k for k, v in MOVE_IDS.items()}
REPEAT_ID, PROBM_ID = "KbtRepeat", "KbtProbm"

# The TreeNodesModel every export carries: kbt's custom nodes, so Groot2 can
# show and edit them.  (kind, ID, [(port, type, default, description)], description)
CUSTOM_MODELS: tuple[tuple[str, str, tuple[tuple[str, str, str | None, str], ...], str], ...] = (
    ("Action", "MoveForward", (),
     ("kbt mf: if the blackboard key motors is 0 this tick, set it to 3 (forward) and return SUCCESS, "
     "else return RUNNING. The caller sets motors to 0 before each tick.")),
    ("Action", "TurnLeft", (), "kbt ml: as MoveForward, motors = 1 (left)."),
    ("Action", "TurnRight", (), "kbt mr: as MoveForward, motors = 2 (right)."),
    ("Decorator", REPEAT_ID, (("count", "unsigned int", None, "successes to count, 1..255"),),
     ("kbt repeat (the paper's): tick the child once per tick; FAILURE on its FAILURE; each SUCCESS "
     "counts one and returns RUNNING until the count-th, which returns SUCCESS. Not BT.CPP's Repeat, "
     "which repeats within one tick.")),
    ("Control", PROBM_ID, (("probs", "std::vector<double>", None,
                            "N-1 unnormalised probabilities, ';'-separated, single precision"),),
     ("kbt probm: on a fresh choice draw r in [0,1) and tick the first child whose cumulative "
     "probability exceeds r (the last takes the rest); resume a RUNNING child.")),
)


# --------------------------------------------------------------------------
# Export


def script_number(x: float) -> str:
    """The exact double value of single-precision `x`, as text BT.CPP's scripts parse back exactly."""
    return repr(float(np.float32(x)))


def _operand_code(o: Entry | Const) -> str:
    return entry_name(o.index) if isinstance(o, Entry) else script_number(o.value)


def compare_code(node: Compare) -> str:
    return f"{_operand_code(node.left)} {'<' if node.op == 'lt' else '>='} {_operand_code(node.right)}"


def btcpp_element(node: Node) -> tuple[str, dict[str, str]]:
    """(element name, attributes) of one node in BT.CPP's compact form."""
    match node:
        case Seq():
            return "Sequence", {}
        case Sel():
            return "Fallback", {}
        case Prob(probs=probs):
            return PROBM_ID, {"probs": ";".join(format_number(p) for p in probs)}
        case Repeat(count=c):
            return REPEAT_ID, {"count": str(c)}
        case Decorator(result=r):
            return ("ForceSuccess" if r == Status.SUCCESS else "ForceFailure"), {}
        case Fixed(result=r):
            return ("AlwaysSuccess" if r == Status.SUCCESS else "AlwaysFailure"), {}
        case Move(motor=m):
            return MOVE_IDS[m], {}
        case Compare():
            return "ScriptCondition", {"code": compare_code(node)}
        case Set(entry=w, value=k):
            return "Script", {"code": f"{entry_name(w)} := {script_number(k)}"}
    raise TypeError(f"not a behaviour-tree node: {node!r}")


def _attrs(attrs: dict[str, str]) -> str:
    return "".join(f" {k}={quoteattr(v)}" for k, v in attrs.items())


def tree_nodes_model(indent: str = "    ") -> list[str]:
    lines = [f"{indent}<TreeNodesModel>"]
    for kind, ident, ports, desc in CUSTOM_MODELS:
        lines.append(f"{indent * 2}<{kind} ID={quoteattr(ident)}>")
        for name, typ, default, pdesc in ports:
            extra = {"default": default} if default is not None else {}
            lines.append(f"{indent * 3}<input_port{_attrs({'name': name, 'type': typ} | extra)}>"
                         f"{escape(pdesc)}</input_port>")
        lines.append(f"{indent * 3}{escape(desc)}")
        lines.append(f"{indent * 2}</{kind}>")
    lines.append(f"{indent}</TreeNodesModel>")
    return lines


def to_btcpp(tree: Node, *, uids: bool = False, indent: str = "    ") -> str:
    """BehaviorTree.CPP 4 XML of `tree`, with a TreeNodesModel for kbt's custom nodes.

    `uids=True` writes the tree as BT.CPP's loggers do (`name`, `_uid` from 1 in
    pre-order, `_fullpath`), for the Groot2 log file.
    """
    head = '<root BTCPP_format="4">' if uids else f'<root BTCPP_format="4" main_tree_to_execute="{MAIN_TREE}">'
    lines = ['<?xml version="1.0" encoding="UTF-8"?>'] if not uids else []
    lines.append(head)
    lines.append(f'{indent}<BehaviorTree ID="{MAIN_TREE}"' + (' _fullpath="">' if uids else ">"))
    uid = 0

    def emit(n: Node, level: int) -> None:
        nonlocal uid
        uid += 1
        tag, attrs = btcpp_element(n)
        if uids:
            attrs = {"name": tag, "_uid": str(uid)} | attrs
        pad = indent * level
        if not n.children:
            lines.append(f"{pad}<{tag}{_attrs(attrs)}/>")
            return
        lines.append(f"{pad}<{tag}{_attrs(attrs)}>")
        for c in n.children:
            emit(c, level + 1)
        lines.append(f"{pad}</{tag}>")

    emit(tree, 2)
    lines.append(f"{indent}</BehaviorTree>")
    lines.extend(tree_nodes_model(indent))
    lines.append("</root>")
    return "\n".join(lines) + "\n"


def _json_number(x: float) -> float | int:
    """Shortest decimal of a single-precision value (a JSON number; read back as float32)."""
    return json.loads(format_number(x))


def to_json_obj(node: Node) -> dict:
    match node:
        case Seq() | Sel():
            return {"node": "seqm" if isinstance(node, Seq) else "selm",
                    "children": [to_json_obj(c) for c in node.children]}
        case Prob(probs=probs):
            return {"node": "probm", "probs": [_json_number(p) for p in probs],
                    "children": [to_json_obj(c) for c in node.children]}
        case Repeat(count=c, child=child):
            return {"node": "repeat", "count": c, "children": [to_json_obj(child)]}
        case Decorator(result=r, child=child):
            return {"node": "successd" if r == Status.SUCCESS else "failured", "children": [to_json_obj(child)]}
        case Fixed(result=r):
            return {"node": "successl" if r == Status.SUCCESS else "failurel"}
        case Move(motor=m):
            return {"node": {MOTOR_FORWARD: "mf", MOTOR_LEFT: "ml", MOTOR_RIGHT: "mr"}[m]}
        case Compare(op=op, left=a, right=b):
            def operand(o):
                return entry_name(o.index) if isinstance(o, Entry) else _json_number(o.value)
            return {"node": f"if{op}", "left": operand(a), "right": operand(b)}
        case Set(entry=w, value=k):
            return {"node": "set", "entry": entry_name(w), "value": _json_number(k)}
    raise TypeError(f"not a behaviour-tree node: {node!r}")


def to_json(tree: Node) -> str:
    """The `kbt-tree-1` JSON text: {"format": "kbt-tree-1", "tree": NODE}."""
    return json.dumps({"format": JSON_FORMAT, "tree": to_json_obj(tree)}, indent=2) + "\n"


# --------------------------------------------------------------------------
# Import: shared


@dataclass
class _Ctx:
    source: str
    text: str
    problems: list[Problem] = field(default_factory=list)

    def error(self, pos: tuple[int, int], message: str) -> None:
        self.problems.append(Problem(pos[0], pos[1], message))

    def fail(self) -> TreeError:
        return TreeError(self.source, self.text, self.problems)


def _entry_index(name: str) -> int | None:
    return ENTRY_BY_NAME.get(name)


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_IDENT = r"[A-Za-z_]\w*"
_COMPARE_RE = re.compile(rf"^\s*({_IDENT}|{_NUMBER})\s*(<=|>=|<|>)\s*({_IDENT}|{_NUMBER})\s*$")
_SET_RE = re.compile(rf"^\s*({_IDENT})\s*:?=\s*({_NUMBER})\s*$")


def _number(text: str) -> float:
    return f32(float(text))


def _compare_from(op: str, a: Entry | Const, b: Entry | Const) -> Compare:
    # a > b is b < a, a <= b is b >= a: exact for the finite values trees hold.
    if op == ">":
        return Compare("lt", b, a)
    if op == "<=":
        return Compare("ge", b, a)
    return Compare("lt" if op == "<" else "ge", a, b)


def _check_compare(node: Compare) -> list[str]:
    out = []
    if not any(isinstance(o, Entry) for o in (node.left, node.right)):
        out.append("comparison of two constants")
    for o in (node.left, node.right):
        m = check_read(o.index) if isinstance(o, Entry) else check_const(o.value)
        if m:
            out.append(m)
    return out


# --------------------------------------------------------------------------
# Import: BehaviorTree.CPP XML


@dataclass
class _El:
    tag: str
    attrs: dict[str, str]
    pos: tuple[int, int]
    children: list[_El] = field(default_factory=list)


def _parse_xml(ctx: _Ctx) -> _El:
    parser = expat.ParserCreate()
    stack: list[_El] = []
    root: list[_El] = []

    def start(tag, attrs):
        el = _El(tag, dict(attrs), (parser.CurrentLineNumber, parser.CurrentColumnNumber + 1))
        if stack:
            stack[-1].children.append(el)
        else:
            root.append(el)
        stack.append(el)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(ctx.text.encode("utf-8"), True)
    except expat.ExpatError as err:
        ctx.error((err.lineno, err.offset + 1), f"not well-formed XML: {expat.errors.messages[err.code]}")
        raise ctx.fail() from None
    return root[0]


_UNMAPPABLE = {
    "SequenceWithMemory": "SequenceWithMemory does not restart after a FAILURE; kbt's seqm is BT.CPP's Sequence",
    "ReactiveSequence": "ReactiveSequence re-ticks earlier children every tick; kbt's seqm resumes (Sequence)",
    "ReactiveFallback": "ReactiveFallback re-ticks earlier children every tick; kbt's selm resumes (Fallback)",
    "Repeat": "BT.CPP's Repeat repeats within one tick; the paper's repeat is KbtRepeat (count)",
    "Inverter": "kbt has no inverter",
}
_LEAF_TAGS = {"AlwaysSuccess": Fixed(Status.SUCCESS), "AlwaysFailure": Fixed(Status.FAILURE)}
_KINDS = {"Action", "Condition", "Control", "Decorator"}


class _XmlBuilder:
    def __init__(self, ctx: _Ctx, trees: dict[str, _El]):
        self.ctx = ctx
        self.trees = trees

    def node(self, el: _El, depth: int, inlining: tuple[str, ...]) -> Node | None:
        ctx = self.ctx
        if depth > MAX_DEPTH:
            ctx.error(el.pos, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        tag, attrs = el.tag, dict(el.attrs)
        attrs.pop("name", None)  # names are labels only
        if tag in _KINDS:
            if "ID" not in attrs:
                ctx.error(el.pos, f"<{tag}> without an ID attribute")
                return None
            tag = attrs.pop("ID")
        if tag == "SubTree":
            return self.subtree(el, attrs, depth, inlining)
        for key in [k for k in attrs if k.startswith("_")]:
            ctx.error(el.pos, f"{tag}: attribute {key} (a BT.CPP pre/post condition or option) has no kbt equivalent")
            return None
        kids = [self.node(c, depth + 1, inlining) for c in el.children]
        if any(k is None for k in kids):
            return None
        if tag in _UNMAPPABLE:
            ctx.error(el.pos, f"{tag} cannot be converted: {_UNMAPPABLE[tag]}")
            return None

        def no_ports(*allowed: str) -> bool:
            extra = [k for k in attrs if k not in allowed]
            if extra:
                ctx.error(el.pos, f"{tag}: unknown port {extra[0]!r}" +
                          (f" (takes {', '.join(allowed)})" if allowed else " (takes none)"))
                return False
            return True

        def arity(n: int) -> bool:
            if len(kids) != n:
                ctx.error(el.pos, f"{tag} takes {n} child{'ren' if n != 1 else ''}, got {len(kids)}")
                return False
            return True

        if tag in ("Sequence", "Fallback", PROBM_ID):
            if not no_ports(*(("probs",) if tag == PROBM_ID else ())):
                return None
            msg = check_arity({"Sequence": "seqm (Sequence)", "Fallback": "selm (Fallback)"}.get(tag, "probm"),
                              len(kids))
            if msg:
                ctx.error(el.pos, msg)
                return None
            if tag == "Sequence":
                return Seq(tuple(kids))
            if tag == "Fallback":
                return Sel(tuple(kids))
            return self.probm(el, attrs, kids)
        if tag in ("ForceSuccess", "ForceFailure"):
            if not (no_ports() and arity(1)):
                return None
            return Decorator(Status.SUCCESS if tag == "ForceSuccess" else Status.FAILURE, kids[0])
        if tag == REPEAT_ID:
            if not (no_ports("count") and arity(1)):
                return None
            text = attrs.get("count")
            if text is None:
                ctx.error(el.pos, f"{REPEAT_ID} needs a count port")
                return None
            if not re.fullmatch(r"\s*\d+\s*", text) or (msg := check_count(int(text))):
                ctx.error(el.pos, f"{REPEAT_ID} count={text!r}: " + (msg if re.fullmatch(r"\s*\d+\s*", text)
                                                                     else "not a whole number"))
                return None
            return Repeat(int(text), kids[0])
        if tag in _LEAF_TAGS or tag in MOVE_BY_ID:
            if not (no_ports() and arity(0)):
                return None
            return _LEAF_TAGS[tag] if tag in _LEAF_TAGS else Move(MOVE_BY_ID[tag])
        if tag in ("ScriptCondition", "Script"):
            if not (no_ports("code") and arity(0)):
                return None
            return self.script(el, tag, attrs.get("code", ""))
        ctx.error(el.pos, f"{tag}: no kbt node corresponds to it (kbt converts Sequence, Fallback, "
                          "ForceSuccess, ForceFailure, AlwaysSuccess, AlwaysFailure, Script, ScriptCondition, "
                          "MoveForward, TurnLeft, TurnRight, KbtRepeat, KbtProbm and SubTree)")
        return None

    def probm(self, el: _El, attrs: dict[str, str], kids: list[Node]) -> Node | None:
        text = attrs.get("probs")
        if text is None:
            self.ctx.error(el.pos, f"{PROBM_ID} needs a probs port")
            return None
        parts = [p.strip() for p in text.split(";")] if text.strip() else []
        if len(parts) != len(kids) - 1:
            self.ctx.error(el.pos, f"{PROBM_ID} with {len(kids)} children needs {len(kids) - 1} probabilities "
                                   f"in probs, got {len(parts)}")
            return None
        probs = []
        for p in parts:
            if not re.fullmatch(_NUMBER, p):
                self.ctx.error(el.pos, f"{PROBM_ID} probs: {p!r} is not a number")
                return None
            v = _number(p)
            if msg := check_prob(v):
                self.ctx.error(el.pos, f"{PROBM_ID} probs: {msg}")
                return None
            probs.append(v)
        return Prob(tuple(probs), tuple(kids))

    def script(self, el: _El, tag: str, code: str) -> Node | None:
        ctx = self.ctx
        if tag == "ScriptCondition":
            m = _COMPARE_RE.match(code)
            if not m:
                ctx.error(el.pos, f"ScriptCondition code={code!r}: kbt converts only 'a < b', 'a >= b' "
                                  "(also > and <=) with entries and numbers")
                return None
            ops = []
            for word in (m.group(1), m.group(3)):
                if re.fullmatch(_NUMBER, word):
                    ops.append(Const(_number(word)))
                elif (i := _entry_index(word)) is not None:
                    ops.append(Entry(i))
                else:
                    ctx.error(el.pos, f"ScriptCondition code={code!r}: {word!r} is not a kbt blackboard entry")
                    return None
            node = _compare_from(m.group(2), ops[0], ops[1])
            msgs = _check_compare(node)
        else:
            m = _SET_RE.match(code)
            if not m:
                ctx.error(el.pos, f"Script code={code!r}: kbt converts only 'entry := number'")
                return None
            i = _entry_index(m.group(1))
            if i is None:
                ctx.error(el.pos, f"Script code={code!r}: {m.group(1)!r} is not a kbt blackboard entry")
                return None
            node = Set(i, _number(m.group(2)))
            msgs = [m for m in (check_write(i), check_const(node.value)) if m]
        if msgs:
            ctx.error(el.pos, f"{tag} code={code!r}: {msgs[0]}")
            return None
        return node

    def subtree(self, el: _El, attrs: dict[str, str], depth: int, inlining: tuple[str, ...]) -> Node | None:
        ctx = self.ctx
        ident = attrs.pop("ID", None)
        attrs.pop("_autoremap", None)
        if ident is None:
            ctx.error(el.pos, "SubTree without an ID")
            return None
        if attrs:
            ctx.error(el.pos, f"SubTree {ident}: port remapping ({next(iter(attrs))}) has no kbt equivalent")
            return None
        if ident not in self.trees:
            ctx.error(el.pos, f"SubTree {ident}: no <BehaviorTree ID={ident!r}> in this file")
            return None
        if ident in inlining:
            ctx.error(el.pos, f"SubTree {ident} includes itself")
            return None
        return self.tree_body(self.trees[ident], depth, inlining + (ident,))

    def tree_body(self, bt: _El, depth: int, inlining: tuple[str, ...]) -> Node | None:
        if len(bt.children) != 1:
            self.ctx.error(bt.pos, f"BehaviorTree {bt.attrs.get('ID', '')!r} must hold exactly one root node, "
                                   f"has {len(bt.children)}")
            return None
        return self.node(bt.children[0], depth, inlining)


def from_btcpp(text: str, source: str = "<string>") -> Node:
    """The kbt tree of BehaviorTree.CPP 4 XML; raise TreeError (located) for what does not map."""
    ctx = _Ctx(source, text)
    root = _parse_xml(ctx)
    if root.tag != "root":
        ctx.error(root.pos, f"expected a <root> element, found <{root.tag}>")
        raise ctx.fail()
    fmt = root.attrs.get("BTCPP_format")
    if fmt != "4":
        ctx.error(root.pos, "only BehaviorTree.CPP 4 XML converts: <root> needs BTCPP_format=\"4\""
                  + (f" (found {fmt!r})" if fmt is not None else ""))
        raise ctx.fail()
    trees: dict[str, _El] = {}
    for el in root.children:
        if el.tag == "BehaviorTree":
            ident = el.attrs.get("ID", "")
            if ident in trees:
                ctx.error(el.pos, f"BehaviorTree ID {ident!r} defined twice")
            trees[ident] = el
        elif el.tag not in ("TreeNodesModel", "include"):
            ctx.error(el.pos, f"unexpected <{el.tag}> in <root>")
        elif el.tag == "include":
            ctx.error(el.pos, "<include> of other files is not supported: inline the trees")
    if ctx.problems:
        raise ctx.fail()
    if not trees:
        ctx.error(root.pos, "no <BehaviorTree> in this file")
        raise ctx.fail()
    main = root.attrs.get("main_tree_to_execute")
    if main is None:
        if len(trees) > 1:
            ctx.error(root.pos, "several BehaviorTrees and no main_tree_to_execute: say which one is the tree")
            raise ctx.fail()
        main = next(iter(trees))
    elif main not in trees:
        ctx.error(root.pos, f"main_tree_to_execute={main!r}: no BehaviorTree with that ID")
        raise ctx.fail()
    node = _XmlBuilder(ctx, trees).tree_body(trees[main], 1, (main,))
    if node is None or ctx.problems:
        raise ctx.fail()
    return tag_probms(node)


# --------------------------------------------------------------------------
# Import: JSON


def _load_json_with_positions(ctx: _Ctx) -> tuple[object, dict[int, int]]:
    """json.loads that also records where each object starts (id(obj) -> offset)."""
    starts: dict[int, int] = {}
    keep: list[object] = []
    decoder = json.JSONDecoder()
    plain = json.decoder.JSONObject

    def parse_object(s_and_end, *args):
        obj, end = plain(s_and_end, *args)
        starts[id(obj)] = s_and_end[1] - 1
        keep.append(obj)
        return obj, end

    decoder.parse_object = parse_object
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    try:
        value = decoder.decode(ctx.text)
    except json.JSONDecodeError as err:
        ctx.error((err.lineno, err.colno), f"not valid JSON: {err.msg}")
        raise ctx.fail() from None
    return value, starts


def _line_col(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset) + 1
    return line, offset - (text.rfind("\n", 0, offset) + 1) + 1


_JSON_LEAVES = {"successl": Fixed(Status.SUCCESS), "failurel": Fixed(Status.FAILURE),
                "mf": Move(MOTOR_FORWARD), "ml": Move(MOTOR_LEFT), "mr": Move(MOTOR_RIGHT)}
_JSON_KEYS = {
    "seqm": {"children"}, "selm": {"children"}, "probm": {"probs", "children"}, "repeat": {"count", "children"},
    "successd": {"children"}, "failured": {"children"}, "iflt": {"left", "right"}, "ifge": {"left", "right"},
    "set": {"entry", "value"}, **{k: set() for k in _JSON_LEAVES},
}


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _JsonBuilder:
    def __init__(self, ctx: _Ctx, starts: dict[int, int]):
        self.ctx = ctx
        self.starts = starts

    def pos(self, obj: object, parent_pos: tuple[int, int]) -> tuple[int, int]:
        off = self.starts.get(id(obj))
        return _line_col(self.ctx.text, off) if off is not None else parent_pos

    def node(self, obj: object, depth: int, parent_pos: tuple[int, int], where: str) -> Node | None:
        ctx = self.ctx
        pos = self.pos(obj, parent_pos)
        if depth > MAX_DEPTH:
            ctx.error(pos, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        if not isinstance(obj, dict):
            ctx.error(pos, f"{where}: expected a node object such as {{\"node\": \"mf\"}}")
            return None
        kind = obj.get("node")
        if not isinstance(kind, str) or kind not in _JSON_KEYS:
            ctx.error(pos, f"{where}: \"node\" must be one of {', '.join(sorted(_JSON_KEYS))}, got {kind!r}")
            return None
        extra = sorted(set(obj) - _JSON_KEYS[kind] - {"node"})
        missing = sorted(_JSON_KEYS[kind] - set(obj))
        if extra or missing:
            ctx.error(pos, f"{where}: {kind} " + (f"has an unknown key {extra[0]!r}" if extra
                                                  else f"needs the key {missing[0]!r}"))
            return None

        def fail(msg: str) -> None:
            ctx.error(pos, f"{where}: {kind}: {msg}")

        kids: list[Node] = []
        if "children" in obj:
            raw = obj["children"]
            if not isinstance(raw, list):
                fail("\"children\" must be a list of nodes")
                return None
            for i, c in enumerate(raw):
                k = self.node(c, depth + 1, pos, f"{where}/children/{i}")
                if k is None:
                    return None
                kids.append(k)
            if kind in ("seqm", "selm", "probm"):
                if msg := check_arity(kind, len(kids)):
                    fail(msg)
                    return None
            elif len(kids) != 1:
                fail(f"takes one child, got {len(kids)}")
                return None
        if kind == "seqm":
            return Seq(tuple(kids))
        if kind == "selm":
            return Sel(tuple(kids))
        if kind == "probm":
            probs = obj["probs"]
            if not isinstance(probs, list) or not all(_is_number(p) for p in probs):
                fail("\"probs\" must be a list of numbers")
                return None
            if len(probs) != len(kids) - 1:
                fail(f"{len(kids)} children need {len(kids) - 1} probabilities, got {len(probs)}")
                return None
            values = tuple(f32(p) for p in probs)
            for v in values:
                if msg := check_prob(v):
                    fail(msg)
                    return None
            return Prob(values, tuple(kids))
        if kind == "repeat":
            c = obj["count"]
            if not isinstance(c, int) or isinstance(c, bool):
                fail("\"count\" must be a whole number")
                return None
            if msg := check_count(c):
                fail(msg)
                return None
            return Repeat(c, kids[0])
        if kind in ("successd", "failured"):
            return Decorator(Status.SUCCESS if kind == "successd" else Status.FAILURE, kids[0])
        if kind in _JSON_LEAVES:
            return _JSON_LEAVES[kind]
        if kind == "set":
            e, v = obj["entry"], obj["value"]
            if not isinstance(e, str) or _entry_index(e) is None:
                fail(f"\"entry\" must be a blackboard entry name, got {e!r}")
                return None
            if not _is_number(v):
                fail(f"\"value\" must be a number, got {v!r}")
                return None
            node = Set(_entry_index(e), f32(v))
            msg = check_write(node.entry) or check_const(node.value)
            if msg:
                fail(msg)
                return None
            return node
        ops = []
        for key in ("left", "right"):
            v = obj[key]
            if isinstance(v, str):
                i = _entry_index(v)
                if i is None:
                    fail(f"\"{key}\": {v!r} is not a blackboard entry")
                    return None
                ops.append(Entry(i))
            elif _is_number(v) and math.isfinite(v):
                ops.append(Const(f32(v)))
            else:
                fail(f"\"{key}\" must be an entry name or a number, got {v!r}")
                return None
        node = Compare(kind[2:], ops[0], ops[1])
        if msgs := _check_compare(node):
            fail(msgs[0])
            return None
        return node


def from_json(text: str, source: str = "<string>") -> Node:
    """The kbt tree of a `kbt-tree-1` JSON text (or a bare node object); TreeError if invalid."""
    ctx = _Ctx(source, text)
    value, starts = _load_json_with_positions(ctx)
    b = _JsonBuilder(ctx, starts)
    top = b.pos(value, (1, 1))
    if isinstance(value, dict) and "node" not in value:
        if value.get("format") != JSON_FORMAT:
            ctx.error(top, f"expected {{\"format\": \"{JSON_FORMAT}\", \"tree\": ...}}, "
                           f"got format {value.get('format')!r}")
            raise ctx.fail()
        extra = sorted(set(value) - {"format", "tree"})
        if extra or "tree" not in value:
            ctx.error(top, f"unknown key {extra[0]!r}" if extra else "needs the key 'tree'")
            raise ctx.fail()
        node = b.node(value["tree"], 1, top, "/tree")
    else:
        node = b.node(value, 1, top, "")
    if node is None or ctx.problems:
        raise ctx.fail()
    return tag_probms(node)


# --------------------------------------------------------------------------


def sniff(text: str) -> str:
    """'xml', 'json' or 'bt' from a text's first significant character."""
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        return "xml" if s[0] == "<" else "json" if s[0] in "{[" else "bt"
    return "bt"


def read_any(text: str, source: str, fmt: str | None = None) -> Node:
    """A tree from kbt text, BT.CPP XML or kbt JSON (`fmt` or sniffed)."""
    from .parse import parse_tree

    fmt = fmt or sniff(text)
    if fmt == "xml":
        return from_btcpp(text, source)
    if fmt == "json":
        return from_json(text, source)
    return parse_tree(text, source)

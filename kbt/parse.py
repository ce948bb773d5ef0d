"""Text -> tree: the lark grammar, then one checking pass over the node table.

`parse_tree(text, source)` returns a validated, probm-tagged `Node` or raises
`TreeError` listing every problem as `source:line:col: message`.
`validate(node)` checks a tree built in code against the same rules.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import math
import re
import sys
from pathlib import Path

# lark imports the third-party `regex` module when it is installed, only to measure terminals that
# use Unicode categories (kbt's grammar has none); hiding it while lark loads saves a tenth of a
# small command's start-up.  Whoever imports `regex` later still gets it.
_hide_regex = "regex" not in sys.modules
if _hide_regex:
    sys.modules["regex"] = None  # type: ignore[assignment]
try:
    import lark
    from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken
finally:
    if _hide_regex:
        del sys.modules["regex"]

from .errors import Problem, TreeError
from .format import format_number
from .lines import BLANK, normalize
from .nodes import (
    ENTRIES,
    ENTRY_BY_NAME,
    MAX_ARITY,
    MAX_DEPTH,
    MAX_REPEAT,
    SPEC_BY_NAME,
    WRITABLE,
    Arg,
    Compare,
    Const,
    Decorator,
    Entry,
    Node,
    NodeSpec,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    f32,
    make_leaf,
    spec_of,
    tag_probms,
    walk,
)
from .nodes import depth as tree_depth
from .treecache import grammar_path

_LARK_OPTIONS = {"parser": "lalr", "propagate_positions": True, "maybe_placeholders": False}


@functools.cache
def _parser() -> lark.Lark:
    """The LALR parser, its tables loaded from kbt's cache (built and cached on first use).

    Building the tables costs more than the rest of a small command's start-up;
    the cache entry is keyed by the grammar, lark's version, the options and the
    Python version, and written atomically (a missing, stale or unreadable entry
    is rebuilt; an unwritable cache only costs the time).
    """
    import hashlib
    import sys

    from .cache import cache_dir

    text = grammar_path().read_text(encoding="utf-8")
    h = hashlib.sha256(text.encode())
    h.update(f"\0{lark.__version__}\0{sorted(_LARK_OPTIONS.items())}\0{sys.version_info[:2]}".encode())
    path = cache_dir() / f"parser-{h.hexdigest()[:16]}.lark"
    # missing, truncated or from another lark: any failure to load means rebuild
    with contextlib.suppress(Exception), open(path, "rb") as f:
        return lark.Lark.load(f)
    parser = lark.Lark(text, **_LARK_OPTIONS)
    _save_parser(parser, path)
    return parser


def _save_parser(parser: lark.Lark, path: Path) -> None:
    import io
    import os

    buf = io.BytesIO()
    parser.save(buf)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)
    except OSError:
        pass
    finally:
        with contextlib.suppress(OSError):  # gone when it was moved into place; or never made
            tmp.unlink()


_TOKEN_TEXT = {
    "LPAR": "'('", "RPAR": "')'", "COMMA": "','", "NAME": "a name",
    "NUMBER": "a number", "$END": "end of file",
}


def _describe(expected: set[str]) -> str:
    names = sorted({_TOKEN_TEXT.get(e, e) for e in expected})
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def _syntax_problem(err: UnexpectedInput, text: str) -> Problem:
    # (kbt's LALR parser reports the end of the text as a "$END" token, never as UnexpectedEOF)
    if isinstance(err, UnexpectedToken):
        exp = _describe(set(err.accepts or err.expected))
        if err.token.type == "$END":
            line, col = _end_position(text)
            return Problem(line, col, f"unexpected end of file: the tree is incomplete (expected {exp})")
        return Problem(err.line, err.column, f"unexpected {err.token.value!r}, expected {exp}")
    if isinstance(err, UnexpectedCharacters):
        return Problem(err.line, err.column, f"unexpected character {text[err.pos_in_stream]!r}")
    return Problem(getattr(err, "line", None) or 1, getattr(err, "column", None) or 1, str(err))


def _end_position(text: str) -> tuple[int, int]:
    stripped = text.rstrip(BLANK + "\n")
    lines = stripped.split("\n")
    return len(lines), len(lines[-1]) + 1


_NOTHING = re.compile(r"(?:[ \t\f\n]|#[^\n]*)*")  # what the grammar ignores: whitespace and comments


def parse_raw(text: str) -> lark.Tree:
    """The grammar's parse of `text` (line ends normalized as everywhere: kbt.lines)."""
    return _parser().parse(normalize(text))


def parse_tree(text: str, source: str = "<string>") -> Node:
    """Parse and validate a tree text; raise `TreeError` with every problem."""
    text = normalize(text)
    if _NOTHING.fullmatch(text):
        line, col = _end_position(text)  # 1:1 when there is nothing but blanks
        raise TreeError(source, text, [Problem(line, col, "no tree here: expected a node such as mf()")])
    try:
        raw = _parser().parse(text)
    except UnexpectedInput as err:
        raise TreeError(source, text, [_syntax_problem(err, text)]) from None
    call = raw.children[0]
    too_deep = _too_deep(call)
    if too_deep is not None:
        raise TreeError(source, text, [too_deep])
    problems: list[Problem] = []
    node = _Builder(problems).node(call)
    if problems or node is None:
        raise TreeError(source, text, problems)
    return tag_probms(node)


def _too_deep(call: lark.Tree) -> Problem | None:
    stack = [(call, 1)]
    while stack:
        t, d = stack.pop()
        if d > MAX_DEPTH:
            return Problem(t.meta.line, t.meta.column,
                           f"tree nested deeper than {MAX_DEPTH} levels")
        stack.extend((c, d + 1) for c in t.children[1:] if isinstance(c, lark.Tree) and c.data == "call")
    return None


# --------------------------------------------------------------------------
# Checks shared by the parser and validate(): each returns a message or None.


def check_count(count: int) -> str | None:
    if not 1 <= count <= MAX_REPEAT:
        return f"repeat count must be 1..{MAX_REPEAT}, got {count}"
    return None


def check_prob(p: float) -> str | None:
    if not math.isfinite(p):
        return f"probability must be a finite number, got {p}"
    if p < 0:
        return f"probability must not be negative, got {format_number(p)}"
    return None


def check_const(k: float) -> str | None:
    if not math.isfinite(k):
        return "constant is out of single-precision range"
    return None


def check_read(index: int) -> str | None:
    if not 1 <= index < len(ENTRIES):
        return f"entry {index} cannot be read by a comparison: trees read entries 1..9"
    return None


def check_write(index: int) -> str | None:
    if index not in WRITABLE:
        name = ENTRIES[index].name if 0 <= index < len(ENTRIES) else str(index)
        return f"set cannot write {name}: only scratchpad (1) and send_signal (2) are writable"
    return None


def check_arity(kind: str, n: int) -> str | None:
    if not 2 <= n <= MAX_ARITY:
        return f"{kind} takes 2 to {MAX_ARITY} children, got {n}"
    return None


# --------------------------------------------------------------------------

_BIG = 10**30  # stands for any whole number too long to convert (Python refuses over 4300 digits)


def _whole_number(text: str) -> int:
    """The value of a whole-number token; any value with more than 30 digits is +-_BIG."""
    digits = text.lstrip("+-").lstrip("0")
    if len(digits) > 30:
        return -_BIG if text.startswith("-") else _BIG
    return -int(digits or "0") if text.startswith("-") else int(digits or "0")


def _shown(text: str) -> str:
    """A token for a message: a very long one is cut, with its length."""
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


_SUFFIXED = re.compile(r"^(seqm|selm|probm)(\d+)$")
_ALL_NAMES = sorted(SPEC_BY_NAME) + [f"{b}{n}" for b in ("seqm", "selm", "probm") for n in (2, 3, 4)]


def _suggest(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def signature(spec: NodeSpec) -> str:
    if spec.name == "probm":
        return "probmN(p0, ..., pN-2, child0, ..., childN-1)"
    if spec.variadic:
        return f"{spec.name}N(child0, ..., childN-1)"
    if spec.params == (Arg.OPERAND, Arg.OPERAND):
        args = ["a", "b"]
    else:
        kinds = {Arg.ENTRY: "entry", Arg.WRITABLE: "entry", Arg.CONST: "constant", Arg.COUNT: "count"}
        args = [kinds[a] for a in spec.params]
    args += ["child"] * spec.n_children
    return f"{spec.name}({', '.join(args)})"


class _Builder:
    def __init__(self, problems: list[Problem]):
        self.problems = problems

    def error(self, item: lark.Tree | lark.Token, message: str) -> None:
        if isinstance(item, lark.Token):
            line, col = item.line, item.column
        else:
            line, col = item.meta.line, item.meta.column
        self.problems.append(Problem(line, col, message))

    def node(self, call: lark.Tree) -> Node | None:
        name_tok, *args = call.children
        name = str(name_tok)
        scalars = [a for a in args if a.data != "call"]
        calls = [a for a in args if a.data == "call"]
        m = _SUFFIXED.match(name)
        spec = SPEC_BY_NAME.get(m.group(1) if m else name)
        if spec is None:  # (a suffixed name matched, or the name is a row of the table)
            self.error(name_tok, f"unknown node {name!r}{_suggest(name, _ALL_NAMES)}")
            for c in calls:
                self.node(c)
            return None
        # Argument layout: scalars first, then children.
        order_ok = all(a.data != "call" for a in args[: len(scalars)])
        if not order_ok and spec.params:
            first_scalar_after = next(a for a in args[args.index(calls[0]):] if a.data != "call")
            self.error(first_scalar_after, f"{name}: arguments come before children: {signature(spec)}")
        children = [self.node(c) for c in calls]
        if spec.variadic:
            return self._composite(call, name_tok, spec, m, scalars, calls, children)
        if len(scalars) != len(spec.params) or len(calls) != spec.n_children:
            got = []
            if len(scalars) != len(spec.params):
                got.append(f"{len(scalars)} argument{'s' * (len(scalars) != 1)}")
            if len(calls) != spec.n_children:
                got.append(f"{len(calls)} child{'ren' * (len(calls) != 1)}")
            self.error(name_tok, f"{name} takes the form {signature(spec)}, got {' and '.join(got)}")
            self._explain_kinds(scalars, spec.params)
            return None
        values = [self.scalar(tok, kind) for tok, kind in zip(scalars, spec.params)]
        if any(v is None for v in values) or any(c is None for c in children):
            return None
        return self._make(call, name_tok, spec, values, children)

    def _explain_kinds(self, scalars: list[lark.Tree], kinds: tuple[Arg, ...]) -> None:
        for tok, kind in zip(scalars, kinds):
            self.scalar(tok, kind)

    def _composite(self, call, name_tok, spec, m, scalars, calls, children) -> Node | None:
        name = str(name_tok)
        n = len(calls)
        if spec.name != "probm" and scalars:
            for item in scalars:
                self.error(item, f"{name} takes only child nodes, not {_what(item)}{_leaf_hint(item)}")
            return None
        if m is not None and _whole_number(m.group(2)) != n:
            self.error(name_tok, f"{_shown(name)} takes {_shown(m.group(2))} children, got {n}")
            return None
        msg = check_arity(spec.name, n)
        if msg:
            self.error(name_tok, msg)
            return None
        if spec.name == "probm":
            if len(scalars) != n - 1:
                self.error(name_tok, f"{name} with {n} children takes {n - 1} "
                           f"probabilit{'y' if n == 2 else 'ies'} before them, got {len(scalars)}")
                return None
            probs = [self.scalar(t, Arg.PROB) for t in scalars]
            if any(p is None for p in probs) or any(c is None for c in children):
                return None
            return Prob(tuple(probs), tuple(children))
        if any(c is None for c in children):
            return None
        return (Seq if spec.name == "seqm" else Sel)(tuple(children))

    def scalar(self, item: lark.Tree, kind: Arg):
        tok = item.children[0]
        text = str(tok)
        if kind in (Arg.ENTRY, Arg.WRITABLE):
            if item.data == "number":
                if not re.fullmatch(r"\d+", text) or _whole_number(text) >= len(ENTRIES):
                    self.error(tok, f"expected a blackboard entry (a name or an index 0..9), "
                                    f"got constant {_shown(text)}")
                    return None
                index = _whole_number(text)
            else:
                index = self.entry(tok)
                if index is None:
                    return None
            msg = check_write(index) if kind == Arg.WRITABLE else check_read(index)
            if msg:
                self.error(tok, msg)
                return None
            return Entry(index)
        if kind == Arg.OPERAND:
            if item.data == "name":
                index = self.entry(tok)
                if index is None:
                    return None
                msg = check_read(index)
                if msg:
                    self.error(tok, msg)
                    return None
                return Entry(index)
            return self.number(tok, check_const, Const)
        if item.data == "name":
            label = {Arg.CONST: "a constant", Arg.COUNT: "a repeat count", Arg.PROB: "a probability"}[kind]
            what = f"blackboard entry {text!r}" if text in ENTRY_BY_NAME else f"name {text!r}"
            hint = f" (did you mean {text}()?)" if text in SPEC_BY_NAME else ""
            self.error(tok, f"expected {label}, got {what}{hint}")
            return None
        if kind == Arg.COUNT:
            if not re.fullmatch(r"[+-]?\d+", text):
                self.error(tok, f"repeat count must be a whole number 1..{MAX_REPEAT}, got {_shown(text)}")
                return None
            count = _whole_number(text)
            if not 1 <= count <= MAX_REPEAT:
                self.error(tok, f"repeat count must be 1..{MAX_REPEAT}, got {_shown(text)}")
                return None
            return count
        check = check_prob if kind == Arg.PROB else check_const
        return self.number(tok, check, lambda v: v)

    def number(self, tok: lark.Token, check, wrap):
        value = f32(float(str(tok)))
        msg = check(value)
        if msg:
            self.error(tok, msg)
            return None
        return wrap(value)

    def entry(self, tok: lark.Token) -> int | None:
        text = str(tok)
        if text in ENTRY_BY_NAME:
            return ENTRY_BY_NAME[text]
        hint = _suggest(text, list(ENTRY_BY_NAME))
        if text in SPEC_BY_NAME:
            hint = f" (a node needs parentheses: {text}())"
        self.error(tok, f"unknown blackboard entry {text!r}{hint}")
        return None

    def _make(self, call, name_tok, spec: NodeSpec, values: list, children: list[Node]) -> Node | None:
        name = spec.name
        if name == "repeat":
            return Repeat(values[0], children[0])
        if name in ("successd", "failured"):
            return Decorator(Status.SUCCESS if name == "successd" else Status.FAILURE, children[0])
        if name == "set":
            return Set(values[0].index, values[1])
        if name.startswith("if"):
            op = "lt" if name.startswith("iflt") else "ge"
            left, right = values  # the left operand is always an entry or a constant already
            if not isinstance(right, (Entry, Const)):
                right = Const(right)  # ifltcon/ifgecon's constant
            if isinstance(left, Const) and isinstance(right, Const):
                self.error(name_tok, f"{name} compares two constants: at least one operand must be a blackboard entry")
                return None
            return Compare(op, left, right)
        return make_leaf(name)


def _leaf_hint(item: lark.Tree) -> str:
    text = str(item.children[0])
    return f" (did you mean {text}()?)" if text in SPEC_BY_NAME else ""


def _what(item: lark.Tree) -> str:
    return f"{'constant' if item.data == 'number' else 'name'} {item.children[0]!s}"


# --------------------------------------------------------------------------


def validate(node: Node) -> list[str]:
    """Every rule the parser enforces, for trees built in code."""
    out: list[str] = []
    if tree_depth(node) > MAX_DEPTH:
        out.append(f"tree nested deeper than {MAX_DEPTH} levels")
    for n in walk(node):
        msgs: list[str | None] = []
        if isinstance(n, (Seq, Sel, Prob)):
            msgs.append(check_arity(spec_of(n).name, len(n.children)))  # seqm, selm, probm: as the parser says it
        if isinstance(n, Prob):
            k = len(n.children)
            if len(n.probs) != k - 1 and msgs[-1] is None:  # (a bad arity is reported once, above)
                msgs.append(f"probm with {k} children takes {k - 1} probabilit{'y' if k == 2 else 'ies'}, "
                            f"got {len(n.probs)}")
            msgs.extend(check_prob(p) for p in n.probs)
        elif isinstance(n, Repeat):
            msgs.append(check_count(n.count))
        elif isinstance(n, Set):
            msgs.append(check_write(n.entry))
            msgs.append(check_const(n.value))
        elif isinstance(n, Compare):
            ops = (n.left, n.right)
            if not any(isinstance(o, Entry) for o in ops):
                msgs.append("comparison of two constants")
            for o in ops:
                msgs.append(check_read(o.index) if isinstance(o, Entry) else check_const(o.value))
        out.extend(m for m in msgs if m)
    return out

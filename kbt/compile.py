"""kbt compile as a library: a tree -> a C header holding its memory image.

The header defines one `uint8_t` array, the image of `kbt.encode` (so
`sizeof` it is tr_size), written one node a line with the node's offset and
name beside it.  A comment on top identifies the tree (source, SHA-256 of
the canonical compact text, the text itself) and its resources.  The C
runtime that ticks the array ships in `kbt/runtime/` (`write_runtime`).
"""

from __future__ import annotations

import hashlib
import re
from importlib import resources as package_files
from pathlib import Path

from .encode import encode, offsets, probm_offsets
from .errors import KbtError, UsageError
from .format import format_tree
from .io import write_atomic
from .nodes import Node, node_name, spec_of, walk
from .resources import DEFAULT_BUDGET, Budget, Resources, resources

RUNTIME_FILES = ("bt.h", "bt.c")
# A name for the array: a C identifier that cannot collide with anything the header meets.  Names
# beginning with '_' are reserved to the implementation at file scope (and '_stdint' would turn the
# header's include guard into glibc's); names ending in '_t' are reserved by POSIX for types.
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
MAX_NAME = 57  # C99 promises 63 significant characters; the longest macro adds "_DEPTH"
_C_KEYWORDS = frozenset((  # C89 to C23, plus the common extensions gcc and clang reserve
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern",
    "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short", "signed",
    "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while",
    "alignas", "alignof", "bool", "constexpr", "false", "nullptr", "static_assert", "thread_local", "true",
    "typeof", "typeof_unqual", "asm", "fortran",
    # <stdint.h> and <stdbool.h> macros that are lowercase or keyword-like
    "noreturn", "complex", "imaginary",
))
# What <stdint.h> defines (C99 7.18, C23 7.22): the types and the limit and constant macros.
_STDINT = re.compile(
    r"u?int(\d+|_least\d+|_fast\d+|ptr|max)_t"
    r"|U?INT(\d+|_LEAST\d+|_FAST\d+|PTR|MAX)_(MIN|MAX|WIDTH)"
    r"|U?INT(\d+|MAX)_C"
    r"|(PTRDIFF|SIZE|SIG_ATOMIC|WCHAR|WINT)_(MIN|MAX|WIDTH)")


class OverBudgetError(KbtError):
    """The tree does not fit the kilobot's budget (a failed check: exit 1)."""

    exit_code = 1


def runtime_source(name: str) -> str:
    """The text of a runtime file shipped in the package (`bt.h`, `bt.c`)."""
    if name not in RUNTIME_FILES:
        raise KeyError(name)
    return (package_files.files("kbt") / "runtime" / name).read_text(encoding="utf-8")


def write_runtime(directory: str | Path) -> list[Path]:
    """Write bt.h and bt.c into `directory` (created if missing), atomically."""
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: not a directory")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in RUNTIME_FILES:
        write_atomic(out / name, runtime_source(name))
        paths.append(out / name)
    return paths


def runtime_names() -> frozenset[str]:
    """Identifiers bt.h defines: a header's names must not collide with them."""
    text = runtime_source("bt.h")
    return frozenset(re.findall(r"#define\s+(\w+)", text) + re.findall(r"\b(bt_\w+)\s*\(", text)
                     + re.findall(r"\(\*(\w+)\)", text))


def check_name(name: str) -> str:
    """`name` if it can name the array: a C identifier, not reserved, free of the names the header
    defines and of those it includes (<stdint.h>, the runtime's bt.h)."""
    if not _IDENT.fullmatch(name):
        why = "it must not begin with '_' (reserved to the C implementation)" if name[:1] == "_" and \
            _IDENT.fullmatch(name.lstrip("_") or "-") else "letters, digits and '_', beginning with a letter"
        raise UsageError(f"--name {name!r}: not a usable C identifier: {why}")
    if len(name) > MAX_NAME:
        raise UsageError(f"--name {name[:20]!r}...: at most {MAX_NAME} characters (C99's 63 significant "
                         "characters, with the header's macro suffixes)")
    if name in _C_KEYWORDS:
        raise UsageError(f"--name {name!r}: a C keyword")
    if name.endswith("_t"):
        raise UsageError(f"--name {name!r}: names ending in '_t' are reserved for types (POSIX)")
    macros = {name, f"{name.upper()}_SIZE", f"{name.upper()}_H", f"{name.upper()}_DEPTH"}
    std = sorted(m for m in macros if _STDINT.fullmatch(m))
    if std:
        raise UsageError(f"--name {name!r}: {std[0]} is defined by <stdint.h>, which the header includes")
    clash = sorted(macros & runtime_names())
    if clash:
        raise UsageError(f"--name {name!r}: {clash[0]} is already defined by the runtime (bt.h)")
    return name


def canonical_text(tree: Node) -> str:
    """The text the header's hash is taken of: the compact canonical form, newline included."""
    return format_tree(tree, compact=True)


def tree_hash(tree: Node) -> str:
    return hashlib.sha256(canonical_text(tree).encode("utf-8")).hexdigest()


def comment_safe(text: str) -> str:
    """`text` made safe inside a C block comment: it cannot end it or open a
    nested one (gcc warns on that), and has no control characters."""
    text = "".join(c if c.isprintable() else "?" for c in text)
    while "*/" in text or "/*" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *")
    return text


def figures(res: Resources, budget: Budget) -> str:
    """The resource figures in one line, as the refusal and the header give them."""
    return (f"{res.nodes} nodes, tr_size {res.tr_size} of {budget.tree_bytes} bytes, depth {res.depth}, "
            f"tr_stack {res.tr_stack} of {budget.stack_bytes} bytes ({budget.stack_per_level} a level), "
            f"r_usage {res.r_usage:.3f}, k {res.k:.3f}")


def check_budget(tree: Node, source: str, budget: Budget = DEFAULT_BUDGET) -> Resources:
    """The tree's resources; `OverBudgetError` with the figures if it does not fit (r_usage > 1)."""
    res = resources(tree, budget)
    if res.r_usage > 1.0:
        raise OverBudgetError(
            f"{source}: over the kilobot's budget, not compiled: {figures(res, budget)}. "
            "Shrink the tree (kbt simplify, kbt size shows the largest subtrees) or pass --force."
        )
    return res


def c_header(tree: Node, source: str, name: str = "bt_tree", budget: Budget = DEFAULT_BUDGET,
             force: bool = False) -> str:
    """The C header text for `tree` (refuses a tree over budget unless `force`)."""
    check_name(name)
    res = resources(tree, budget) if force else check_budget(tree, source, budget)
    image = encode(tree)
    macro = name.upper()
    probms = probm_offsets(tree)
    draws = ", ".join(f"{off}: {key}" for off, key in probms.items()) or "none"
    head = [
        "Generated by `kbt compile`: a behaviour tree as the memory image the kbt",
        "runtime ticks in place (`kbt compile --runtime DIR` writes bt.h and bt.c).",
        "",
        f"source:    {comment_safe(source)}",
        f"sha256:    {tree_hash(tree)}",
        "           (of the canonical line below, newline included)",
        f"canonical: {comment_safe(canonical_text(tree).rstrip(chr(10)))}",
        f"resources: {figures(res, budget)}",
    ]
    if res.r_usage > 1.0:
        head.append("WARNING:   over the kilobot's budget (compiled with --force)")
    head += [
        f"probm draw streams (byte offset: key): {draws}",
        "",
        f"Use: bt_init({name}, sizeof {name}) once, then bt_tick({name}, bb, draw) each",
        "control step.  The nodes keep their memory in the array, so it lives in RAM:",
        "include this header in one .c file only.",
    ]
    lines = ["/* " + head[0]] + [(" * " + h).rstrip() for h in head[1:]] + [" */"]
    lines += [
        f"#ifndef {macro}_H",
        f"#define {macro}_H",
        "",
        "#include <stdint.h>",
        "",
        f"#define {macro}_SIZE {len(image)}u /* bytes: tr_size */",
        f"#define {macro}_DEPTH {res.depth}u /* levels of recursion bt_tick needs */",
        "",
        f"static uint8_t {name}[{macro}_SIZE] = {{",
    ]
    at = offsets(tree)
    nodes = list(walk(tree))
    levels = _levels(tree)
    width = len(str(len(image)))
    for i, node in enumerate(nodes):
        size = spec_of(node).size(node)
        chunk = image[at[i] : at[i] + size]
        label = "  " * levels[i] + node_name(node)
        data = ", ".join(f"0x{b:02x}" for b in chunk)
        comma = "," if i < len(nodes) - 1 else ""
        lines.append(f"    /* {at[i]:>{width}} {label:<24} */ {data}{comma}")
    lines += ["};", "", f"#endif /* {macro}_H */", ""]
    return "\n".join(lines)


def _levels(tree: Node) -> list[int]:
    """Depth of each node below the root, pre-order."""
    out: list[int] = []
    stack = [(tree, 0)]
    while stack:
        n, d = stack.pop()
        out.append(d)
        stack.extend((c, d + 1) for c in reversed(n.children))
    return out

"""Status files drawn on a tree by `kbt show --status`: a trace's tick or a coverage."""

from __future__ import annotations

import json

from .errors import UsageError
from .format import format_tree
from .nodes import Node, count_nodes
from .show import count_note, status_note

TRACE_FORMAT = "kbt-trace-1"
COVERAGE_FORMAT = "kbt-coverage-1"
_CODES = {"SUCCESS": 0, "FAILURE": 1, "RUNNING": 2}


def _same_tree(tree: Node, text: str | None, source: str) -> None:
    if text is not None and text.strip() != format_tree(tree, compact=True).strip():
        raise UsageError(f"{source}: this file is about another tree: {text.strip()[:80]}")


def _loads(line: str, source: str, lineno: int) -> dict:
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as err:
        raise UsageError(f"{source}:{lineno}:{err.colno}: not JSON: {err.msg}") from None
    if not isinstance(obj, dict):
        raise UsageError(f"{source}:{lineno}:1: expected a JSON object")
    return obj


def notes_from_file(tree: Node, text: str, source: str, tick: int | None) -> tuple[list, str, str]:
    """(per-node notes, text for unmarked nodes, title) for a trace or coverage file."""
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise UsageError(f"{source}: empty: expected a trace (kbt trace --json) or a coverage (kbt sim --coverage --json)")
    first_line, first = lines[0]
    if first.lstrip().startswith("{") and len(lines) > 1 and not first.rstrip().endswith("}"):
        head = _loads(text, source, 1)  # a pretty-printed JSON document
        lines = []
    else:
        head = _loads(first, source, first_line)
    if isinstance(head.get("coverage"), dict):  # a `kbt sim --coverage --json` report
        head = head["coverage"]
    fmt = head.get("format")
    n = count_nodes(tree)
    if fmt == COVERAGE_FORMAT:
        if tick is not None:
            raise UsageError("--tick is for traces; a coverage has no ticks")
        _same_tree(tree, head.get("tree"), source)
        rows = head.get("nodes")
        if not isinstance(rows, list) or len(rows) != n:
            raise UsageError(f"{source}: 'nodes' must list the tree's {n} nodes")
        notes = [count_note(r["ticks"], r["success"], r["failure"], r["running"]) for r in rows]
        return notes, "[bold red]never ticked[/]", f"coverage: {head.get('runs', '?')} runs x {head.get('robots', '?')} robots"
    if fmt != TRACE_FORMAT:
        raise UsageError(f"{source}:{first_line}:1: expected format {TRACE_FORMAT} or {COVERAGE_FORMAT}, got {fmt!r}")
    _same_tree(tree, head.get("tree"), source)
    ticks = [(ln, _loads(s, source, ln)) for ln, s in lines[1:]]
    if not ticks:
        raise UsageError(f"{source}: the trace has no ticks")
    if tick is None:
        if len(ticks) > 1:
            raise UsageError(f"{source}: {len(ticks)} ticks ({ticks[0][1].get('tick')}..{ticks[-1][1].get('tick')}): "
                             "choose one with --tick N")
        ln, rec = ticks[0]
    else:
        found = [(ln, r) for ln, r in ticks if r.get("tick") == tick]
        if not found:
            raise UsageError(f"--tick {tick}: not in {source} (ticks {ticks[0][1].get('tick')}..{ticks[-1][1].get('tick')})")
        ln, rec = found[0]
    notes: list = [None] * n
    for item in rec.get("nodes", []):
        if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], int) and 0 <= item[0] < n
                and item[1] in _CODES):
            raise UsageError(f"{source}:{ln}: bad node status {item!r}")
        notes[item[0]] = status_note(_CODES[item[1]])
    title = f"tick {rec.get('tick')}: root {rec.get('status')}, motors {rec.get('motors')}"
    return notes, "[dim]not ticked[/]", title

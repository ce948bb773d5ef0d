"""Pictures of a tree: a rich tree for the terminal and Graphviz dot text."""

from __future__ import annotations

from .format import _scalars
from .nodes import Compare, Decorator, Fixed, Move, Node, Prob, Repeat, Sel, Seq, Set, count_nodes, node_name

_STYLE = {Seq: "bold cyan", Sel: "bold magenta", Prob: "bold yellow", Repeat: "yellow",
          Decorator: "yellow", Fixed: "dim", Move: "green", Compare: "blue", Set: "red"}


def label(node: Node) -> str:
    args = _scalars(node)
    if isinstance(node, Prob):
        return f"{node_name(node)} p={', '.join(args)}"
    if node.children:
        return node_name(node) + (f" {', '.join(args)}" if args else "")
    return f"{node_name(node)}({', '.join(args)})"


# Node statuses as the trace, `show --status` and coverage draw them.
STATUS_MARK = {0: ("SUCCESS", "\u2714", "bold green"), 1: ("FAILURE", "\u2718", "bold red"),
               2: ("RUNNING", "\u25b6", "bold yellow")}


def status_note(status: int | None) -> str | None:
    """The rich markup after a node's label for its status this tick (None: not ticked)."""
    if status is None or status < 0:
        return None
    name, sym, style = STATUS_MARK[status]
    return f"[{style}]{sym} {name}[/]"


def count_note(ticks: int, success: int, failure: int, running: int) -> str | None:
    """Coverage: the node's tick count and results; None for a node never ticked."""
    if ticks == 0:
        return None
    parts = [f"[bold]{ticks:,}[/] ticks"]
    for n, (_, sym, style) in zip((success, failure, running), STATUS_MARK.values(), strict=True):
        if n:
            parts.append(f"[{style}]{sym}{n:,}[/]")
    return " ".join(parts)


def rich_tree(node: Node, notes: list[str | None] | None = None, missing: str = "[dim]not ticked[/]",
              prune: bool = False):
    """The tree for the terminal; with `notes` (one per pre-order node, rich markup) annotated.

    With notes, a node whose note is None is drawn dim and followed by `missing`;
    `prune` then folds its subtree into one line.
    This is the one renderer of `kbt show`, `kbt show --status`, `kbt trace`
    and `kbt sim --coverage`.
    """
    from rich.markup import escape
    from rich.tree import Tree

    counter = 0

    def make(n: Node, parent) -> None:
        nonlocal counter
        me = counter
        counter += 1
        if notes is None:
            text = f"[{_STYLE[type(n)]}]{escape(label(n))}[/]"
        elif notes[me] is None:
            text = f"[dim]{escape(label(n))}[/]  {missing}"
        else:
            text = f"[{_STYLE[type(n)]}]{escape(label(n))}[/]  {notes[me]}"
        branch = parent.add(text) if parent is not None else Tree(text, guide_style="dim")
        if prune and notes is not None and notes[me] is None and n.children:
            hidden = count_nodes(n) - 1
            counter += hidden
            branch.add(f"[dim]... {hidden} node{'s' if hidden != 1 else ''} below[/]")
            return branch
        for c in n.children:
            make(c, branch)
        return branch

    return make(node, None)


def to_dot(node: Node, name: str = "tree") -> str:
    """Graphviz text: composites as boxes, leaves as ellipses, children left to right."""
    lines = [f'digraph "{name}" {{', "  node [fontname=Helvetica];", "  ordering=out;"]
    counter = 0
    stack: list[tuple[Node, int | None]] = [(node, None)]
    while stack:
        n, parent = stack.pop()
        me = counter
        counter += 1
        shape = "box" if n.children else "ellipse"
        text = label(n).replace("\\", "\\\\").replace('"', '\\"')
        lines.append(f'  n{me} [label="{text}", shape={shape}];')
        if parent is not None:
            lines.append(f"  n{parent} -> n{me};")
        stack.extend((c, me) for c in reversed(n.children))
    lines.append("}")
    return "\n".join(lines) + "\n"

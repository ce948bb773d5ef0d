"""Pictures of a tree: a rich tree for the terminal and Graphviz dot text."""

from __future__ import annotations

from .format import _scalars
from .nodes import Compare, Decorator, Fixed, Move, Node, Prob, Repeat, Sel, Seq, Set, node_name

_STYLE = {Seq: "bold cyan", Sel: "bold magenta", Prob: "bold yellow", Repeat: "yellow",
          Decorator: "yellow", Fixed: "dim", Move: "green", Compare: "blue", Set: "red"}


def label(node: Node) -> str:
    args = _scalars(node)
    if isinstance(node, Prob):
        return f"{node_name(node)} p={', '.join(args)}"
    if node.children:
        return node_name(node) + (f" {', '.join(args)}" if args else "")
    return f"{node_name(node)}({', '.join(args)})"


def rich_tree(node: Node):
    from rich.markup import escape
    from rich.tree import Tree

    def make(n: Node, parent) -> None:
        text = f"[{_STYLE[type(n)]}]{escape(label(n))}[/]"
        branch = parent.add(text) if parent is not None else Tree(text, guide_style="dim")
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

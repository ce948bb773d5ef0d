"""A comparison repeated within one tick of a sequence or selector is known.

In `seqm(c, x, c)` the second `c` is ticked only after the first succeeded;
if nothing between them can return RUNNING (which would end the tick: the
next tick has new sensor values) or write an entry `c` reads, it succeeds
again.  Its negation (`iflt` for `ifge` on the same operands) fails.  In a
selector the earlier one failed.  Reached on a resumed tick?  The sequence
resumes only at a child that can return RUNNING, and such a child ends what
is known, so what is known was always established in the same tick.
"""

from __future__ import annotations

from ..nodes import Compare, Entry, Fixed, Node, Sel, Seq, Status, node_name
from .analysis import Analysis, R, describe
from .engine import Change, Rule


def negation(c: Compare) -> Compare:
    return Compare("lt" if c.op == "ge" else "ge", c.left, c.right)


def _reads(c: Compare) -> set[int]:
    return {o.index for o in (c.left, c.right) if isinstance(o, Entry)}


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, (Seq, Sel)):
        return None
    passed = isinstance(node, Seq)  # a child we move past succeeded in a sequence, failed in a selector
    known: dict[Compare, bool] = {}
    first: dict[Compare, Compare] = {}
    for i, c in enumerate(node.children[: an.reachable_count(node)]):
        if isinstance(c, Compare):
            if c in known:
                ok = known[c]
                leaf = Fixed(Status.SUCCESS if ok else Status.FAILURE)
                kids = node.children[:i] + (leaf,) + node.children[i + 1:]
                earlier = first[c]
                how = "succeeded" if passed else "failed"
                return Change(
                    node.__class__(kids),
                    f"{describe(earlier)} {how} earlier in this {node_name(node)} in the same tick "
                    f"and nothing in between writes what it reads, so {describe(c)} here always "
                    f"{'succeeds' if ok else 'fails'}: {describe(leaf)}",
                    at=(i,))
            known[c], known[negation(c)] = passed, not passed
            first[c] = first[negation(c)] = c
            continue
        info = an.info(c)
        if info.can & R:
            known.clear()
        elif info.writes:
            for k in [k for k in known if _reads(k) & info.writes]:
                del known[k]
    return None


known_conditions = Rule("known_conditions", _rewrite,
                        "a comparison already decided earlier in the same tick of a sequence or selector")

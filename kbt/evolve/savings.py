"""Exact savings: fitness values known without simulating, or shared between equivalent trees.

Two facts, each exact for kbt's simulator (kbt/sim), so a run with savings
writes the same trees and fitness values as a run without them; only the
counters of simulations differ (tests/test_evolve_savings.py compares every
output file of both):

1. A tree that can never tick a move node never sets `motors`: every robot
   keeps its motors off for the whole run.  With motors off the simulator
   applies no velocity at all (no noise, no bias), so a robot moves only if
   something pushes it, and in a start grid whose discs do not touch and lie
   inside the walls nothing does.  No robot ever changes region, none brings
   food to the nest: fitness exactly 0 in every run.  "Can never tick a
   move" is decided by the simplifier's analysis (kbt/simplify/analysis.py):
   the moves reachable through the children a sequence, selector or probm
   can ever tick.  The simplified tree is checked too: `kbt simplify`
   preserves `motors` on every tick, so no move left after simplifying means
   none is ever ticked.

2. `kbt simplify` preserves `motors`, `send_signal` and the root status on
   every tick, for any sensor inputs and any probm draws keyed by the probm's
   tag (its pre-order position in the original tree).  The simulator draws a
   probm's random numbers by a counter-based hash of (run, tag, step, robot),
   so two trees whose simplified forms are the same text with the same probm
   tags behave identically, robot by robot, in every run.  Their fitness
   differs only through the derating k of equation 2, which depends on the
   original tree's size: the key therefore includes k.  Trees with one key
   are simulated once (the first of them, the original text) and share the
   result.
"""

from __future__ import annotations

import math
from collections import OrderedDict

from ..format import format_tree
from ..nodes import Decorator, Move, Node, Prob, Repeat, Sel, Seq, walk
from ..parse import parse_tree
from ..resources import resources
from ..simplify import simplify
from ..simplify.analysis import Analysis, reachable_children


def can_move(tree: Node) -> bool:
    """Whether some tick can reach a move node (an over-approximation: False is certain)."""
    analysis = Analysis(tree)
    stack = [tree]
    while stack:
        n = stack.pop()
        if isinstance(n, Move):
            return True
        if isinstance(n, (Seq, Sel)):
            stack.extend(n.children[: analysis.reachable_count(n)])
        elif isinstance(n, Prob):
            stack.extend(c for c, ok in zip(n.children, reachable_children(n.probs)) if ok)
        elif isinstance(n, (Repeat, Decorator)):
            stack.extend(n.children)
    return False


def motionless_world(world: dict) -> bool:
    """Whether robots whose motors stay off never move in this world (World.to_dict() form).

    True when the start grid's discs neither touch each other nor the walls:
    then no contact ever pushes a robot (see the module docstring).
    """
    r = float(world.get("robot_radius", 0.016))
    spacing = float(world.get("grid_spacing", 0.05))
    cols, rows = int(world.get("grid_cols", 5)), int(world.get("grid_rows", 5))
    half_w = (cols - 1) * spacing / 2 + r
    half_h = (rows - 1) * spacing / 2 + r
    apart = spacing > 2 * r or cols * rows <= 1
    inside = (half_w < float(world.get("arena_width", 3.0)) / 2
              and half_h < float(world.get("arena_height", 2.0)) / 2)
    return bool(apart and inside and math.isfinite(half_w + half_h))


def probm_tags(tree: Node) -> tuple[int, ...]:
    return tuple(n.tag for n in walk(tree) if isinstance(n, Prob))


def key_of(tree: Node) -> tuple | None:
    """None if `tree` never moves; else the key trees simulated once share (uncached)."""
    if not can_move(tree):
        return None
    simple = simplify(tree)
    if not any(isinstance(n, Move) for n in walk(simple)):
        return None
    return (format_tree(simple, compact=True).rstrip("\n"), probm_tags(simple), resources(tree).k)


_KEYS: OrderedDict[str, tuple | None] = OrderedDict()  # canonical text -> key, least recently used first
KEYS_CACHED = 4096
_MISSING = object()


def savings_key(text: str, tree: Node | None = None) -> tuple | None:
    """None if the tree `text` never moves; else the key trees simulated once share.

    `tree`, if given, must be `parse_tree(text)` (evolve passes the node it
    builds from the DEAP expression, which spares the parse).  The key is a
    function of the text alone, so it is cached by the text (the least
    recently used of more than `KEYS_CACHED` are dropped): the cache changes
    how fast, never what.
    """
    key = _KEYS.get(text, _MISSING)
    if key is _MISSING:
        key = key_of(parse_tree(text, "<evolved tree>") if tree is None else tree)
        _KEYS[text] = key
        if len(_KEYS) > KEYS_CACHED:
            _KEYS.popitem(last=False)
    else:
        _KEYS.move_to_end(text)
    return key  # type: ignore[return-value]

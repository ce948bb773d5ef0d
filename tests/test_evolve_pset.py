"""The DEAP primitive set, conversions and operators: typed validity, round trips, limits."""

from __future__ import annotations

import copy
import random
from pathlib import Path

import pytest
from deap import gp

from kbt.evolve.convert import NotInPrimitiveSet, from_node, from_text, text_of, to_node
from kbt.evolve.operators import Individual, Variation, breed, new_individual, toolbox
from kbt.evolve.pset import (
    BT,
    COMPOSITE_ARITIES,
    EPHEMERALS,
    bt_depth,
    bt_size,
    gen_full,
    gen_grow,
    gen_half_and_half,
    primitive_set,
)
from kbt.format import format_tree
from kbt.nodes import SPECS, Compare, Const, Prob, Repeat, Set, count_nodes, depth, f32, walk
from kbt.parse import parse_tree, validate
from kbt.randtree import random_tree
from kbt.resources import Budget

TREES = Path(__file__).parent.parent / "trees"


def _well_typed(expr) -> bool:
    """Every primitive's argument types match the return types of its arguments."""
    stack = [BT]
    for node in expr:
        if not stack or stack.pop() is not node.ret:
            return False
        stack.extend(reversed(getattr(node, "args", ())))
    return not stack


def _random_exprs(n: int, seed: int, lo: int = 1, hi: int = 6):
    random.seed(seed)
    pset = primitive_set()
    gens = (gen_grow, gen_full, gen_half_and_half)
    return [gens[i % 3](pset, lo, hi) for i in range(n)]


def test_primitive_set_is_the_node_table():
    pset = primitive_set()
    names = {p.name for p in pset.primitives[BT]} | {t.name for t in pset.terminals[BT]}
    expected = set()
    for spec in SPECS:
        if spec.evolved:
            expected |= {f"{spec.name}{n}" for n in COMPOSITE_ARITIES} if spec.variadic else {spec.name}
    assert names == expected
    assert "iflt" not in names and "ifge" not in names  # generic forms are not evolved
    assert "seqm4" in names and "probm3" in names and "seqm5" not in names
    probm3 = pset.mapping["probm3"]
    assert [t.__name__ for t in probm3.args] == ["Probability", "Probability", "BT", "BT", "BT"]
    assert [t.__name__ for t in pset.mapping["set"].args] == ["WriteIndex", "Constant"]


def test_types_hash_to_fixed_values():
    # cxOnePoint picks from a set of types: its order must not depend on id().
    from kbt.evolve import pset as ps

    types = [ps.BT, ps.ReadIndex, ps.WriteIndex, ps.Constant, ps.Count, ps.Probability]
    assert [hash(t) for t in types] == [1, 2, 3, 4, 5, 6]
    assert list(set(reversed(types))) == types  # noqa: C414 (the point: insertion order does not matter)


def test_generated_trees_are_typed_valid_and_round_trip():
    for expr in _random_exprs(500, seed=1):
        assert _well_typed(expr)
        node = to_node(expr)
        assert validate(node) == []
        assert depth(node) == bt_depth(expr) and count_nodes(node) == bt_size(expr)
        assert from_node(node) == expr
        text = text_of(expr)
        assert parse_tree(text) == node
        assert from_text(text) == expr
        assert format_tree(node, compact=True).rstrip("\n") == text


def test_generated_depths_respect_bounds():
    pset = primitive_set()
    random.seed(2)
    for lo, hi in ((1, 1), (2, 4), (3, 6)):
        for _ in range(300):
            d = bt_depth(gen_grow(pset, lo, hi))
            assert d <= hi
            f = gen_full(pset, lo, hi)
            assert lo <= bt_depth(f) <= hi


def test_ephemerals_have_the_paper_ranges_and_are_single_precision():
    seen: dict[str, set] = {name: set() for name, _, _ in EPHEMERALS.values()}
    for expr in _random_exprs(800, seed=3):
        for node in expr:
            if node.ret is not BT:
                lo, hi = next(r for n, _, r in EPHEMERALS.values() if n == node.name)
                assert lo <= node.value <= hi
                if isinstance(node.value, float):
                    assert f32(node.value) == node.value
                seen[node.name].add(node.value)
    assert seen["count"] == set(range(1, 10))
    assert seen["read_index"] == set(range(1, 10))
    assert seen["write_index"] == {1, 2}
    assert min(seen["constant"]) < -0.9 and max(seen["constant"]) > 0.9
    assert min(seen["probability"]) < 0.1 and max(seen["probability"]) > 0.9


def test_paper_tree_converts_both_ways():
    tree = parse_tree((TREES / "paper_fig5.bt").read_text())
    assert to_node(from_node(tree)) == tree


def test_random_kbt_trees_convert_or_are_refused():
    """randtree covers nodes outside the primitive set: each converts exactly or is refused."""
    rng = random.Random(4)
    converted = refused = 0
    for _ in range(2000):
        tree = random_tree(rng, max_depth=5, max_arity=4)
        in_set = all(_evolvable(n) for n in walk(tree))
        if in_set:
            assert to_node(from_node(tree)) == tree
            converted += 1
        else:
            with pytest.raises(NotInPrimitiveSet):
                from_node(tree)
            refused += 1
    assert converted > 50 and refused > 50


def _evolvable(n) -> bool:
    match n:
        case Prob(probs=ps):
            return all(0 <= p <= 1 for p in ps)
        case Repeat(count=c):
            return 1 <= c <= 9
        case Set(value=k):
            return -1 <= k <= 1
        case Compare(left=a, right=b):
            return not isinstance(a, Const) and (not isinstance(b, Const) or -1 <= b.value <= 1)
    return len(n.children) in (0, 1, 2, 3, 4)


def test_to_node_draws_no_random_numbers():
    expr = _random_exprs(1, seed=5)[0]
    state = random.getstate()
    from_node(to_node(expr))
    assert random.getstate() == state


def _population(n: int, v: Variation, seed: int) -> list[Individual]:
    random.seed(seed)
    pop = [new_individual(v) for _ in range(n)]
    for ind in pop:
        ind.fitness.values = (random.random(),)
    return pop


def test_breed_keeps_elite_and_validity_under_a_tight_depth_limit():
    v = Variation(max_depth=6, init_min_depth=2, init_max_depth=5, subtree_max_depth=4)
    pop = _population(25, v, seed=6)
    for gen in range(40):
        best3 = sorted(pop, key=lambda i: -i.fitness.values[0])[:3]
        new = breed(pop, v)
        assert len(new) == 25
        for e, b in zip(new[:3], best3):
            assert list(e) == list(b) and e.fitness.values == b.fitness.values
        assert all(not ind.fitness.valid for ind in new[3:])
        for ind in new:
            assert _well_typed(ind) and bt_depth(ind) <= 6
            assert validate(to_node(ind)) == []
            ind.fitness.values = (random.random(),) if not ind.fitness.valid else ind.fitness.values
        pop = new


def test_default_depth_limit_is_the_stack_budget():
    assert Variation().max_depth == Budget().max_depth() == 31


def _only(**p) -> Variation:
    zero = {"crossover": 0.0, "mut_subtree": 0.0, "mut_shrink": 0.0, "mut_node": 0.0, "mut_ephemeral": 0.0}
    return Variation(**{**zero, **p})


def _shape(expr) -> list:
    return [n.name if n.ret is BT else n.ret for n in expr]


@pytest.mark.parametrize("op", ["mut_ephemeral", "mut_node", "mut_shrink", "mut_subtree", "crossover"])
def test_each_operator_does_what_it_says(op):
    v = _only(**{op: 1.0})
    tb = toolbox(v)
    random.seed(7)
    changed = 0
    for _ in range(300):
        a, b = new_individual(v), new_individual(v)
        before = (copy.deepcopy(a), copy.deepcopy(b))
        if op == "crossover":
            a, b = tb.mate(a, b)
            # One subtree of one type traded: the total content is preserved.
            assert sorted(map(str, a + b)) == sorted(map(str, before[0] + before[1]))
        else:
            (a,) = getattr(tb, op)(a)
            if op == "mut_ephemeral":
                assert _shape(a) == _shape(before[0])
                assert sum(x.value != y.value for x, y in zip(a, before[0]) if x.ret is not BT) <= 1
            elif op == "mut_node":
                assert len(a) == len(before[0])
                assert [n.arity for n in a] == [n.arity for n in before[0]]
            elif op == "mut_shrink":
                assert bt_size(a) <= bt_size(before[0])
        assert _well_typed(a) and _well_typed(b)
        changed += list(a) != list(before[0])
    assert changed > 50


def test_static_limit_rejects_too_deep_offspring():
    v = _only(mut_subtree=1.0)
    v = Variation(**{**v.__dict__, "max_depth": 3, "init_min_depth": 3, "init_max_depth": 3,
                     "subtree_min_depth": 3, "subtree_max_depth": 3})
    tb = toolbox(v)
    random.seed(8)
    for _ in range(200):
        ind = new_individual(v)
        (out,) = tb.mut_subtree(ind)
        assert bt_depth(out) <= 3


def test_individual_copies_keep_fitness_and_birth():
    ind = Individual(gp.PrimitiveTree(_random_exprs(1, seed=9)[0]))
    ind.fitness.values = (0.5,)
    ind.born = 4
    c = copy.deepcopy(ind)
    assert c.fitness.values == (0.5,) and c.born == 4 and list(c) == list(ind)

"""Individuals and the paper's variation step, with DEAP's own operators.

Individuals are plain subclasses of DEAP's classes rather than
`creator.create` products: `creator` registers classes in a module-wide
namespace and warns when a name is created twice (on re-import, or when two
runs share a process), and these two classes are all it would give us.

Every operator draws from the module-level `random`, which the generational
loop points at the lineage's own stream while it breeds
(kbt/evolve/streams.py); that stream is seeded once per lineage and saved in
every checkpoint.
"""

from __future__ import annotations

import copy
import functools
import random
from dataclasses import dataclass

from deap import base, gp, tools

from ..resources import Budget
from .pset import bt_depth, gen_grow, gen_half_and_half, primitive_set


class FitnessMax(base.Fitness):
    weights = (1.0,)


class Individual(gp.PrimitiveTree):
    """A DEAP tree with a (maximised) fitness, the generation it was evaluated in, its evaluations."""

    def __init__(self, content):
        super().__init__(content)
        self.fitness = FitnessMax()
        self.born = -1
        self.evals: list[float] = []  # the fitness of each evaluation (strategy `noise` averages them)


@dataclass(frozen=True)
class Variation:
    """Table 3's variation parameters (and the tree-shape ones the paper left open)."""

    elite: int = 3
    tournament: int = 3
    crossover: float = 0.8
    mut_subtree: float = 0.05
    mut_shrink: float = 0.1
    mut_node: float = 0.5
    mut_ephemeral: float = 0.5
    max_depth: int = Budget().max_depth()  # kbt levels (a lone leaf is 1): the stack budget
    init_min_depth: int = 2
    init_max_depth: int = 5
    subtree_min_depth: int = 1
    subtree_max_depth: int = 3


def new_individual(v: Variation) -> Individual:
    return Individual(gen_half_and_half(primitive_set(), v.init_min_depth, v.init_max_depth))


@functools.cache
def toolbox(v: Variation) -> base.Toolbox:
    """DEAP operators for `v`, each that can deepen a tree wrapped in the stack-budget limit."""
    pset = primitive_set()
    tb = base.Toolbox()
    tb.register("mate", gp.cxOnePoint)
    tb.register("expr_mut", gen_grow, min_=v.subtree_min_depth, max_=v.subtree_max_depth)
    tb.register("mut_subtree", gp.mutUniform, expr=tb.expr_mut, pset=pset)
    tb.register("mut_shrink", gp.mutShrink)
    tb.register("mut_node", gp.mutNodeReplacement, pset=pset)
    tb.register("mut_ephemeral", gp.mutEphemeral, mode="one")
    # Shrink and node replacement never deepen a tree; crossover and subtree
    # replacement can, so an offspring past the budget is replaced by a parent.
    limit = gp.staticLimit(key=bt_depth, max_value=v.max_depth)
    tb.decorate("mate", limit)
    tb.decorate("mut_subtree", limit)
    return tb


def breed(population: list[Individual], v: Variation) -> list[Individual]:
    """The next generation: elite copied with their fitness, then bred offspring (fitness invalid).

    Paper, section 3: the elite pass unchanged; the rest are chosen by
    tournament, crossed over in pairs, then mutated by subtree replacement,
    shrink, node replacement and ephemeral change, in that order.
    """
    tb = toolbox(v)
    elite = [copy.deepcopy(ind) for ind in tools.selBest(population, v.elite)]
    offspring = [copy.deepcopy(ind) for ind in
                 tools.selTournament(population, len(population) - v.elite, v.tournament)]
    for i in range(1, len(offspring), 2):
        if random.random() < v.crossover:
            offspring[i - 1], offspring[i] = tb.mate(offspring[i - 1], offspring[i])
    mutations = ((v.mut_subtree, tb.mut_subtree), (v.mut_shrink, tb.mut_shrink),
                 (v.mut_node, tb.mut_node), (v.mut_ephemeral, tb.mut_ephemeral))
    for i in range(len(offspring)):
        for p, mutate in mutations:
            if random.random() < p:
                (offspring[i],) = mutate(offspring[i])
    for ind in offspring:
        # Every non-elite individual is evaluated, changed or not: the paper
        # counts three unevaluated individuals per generation, the elite.
        del ind.fitness.values
    return elite + offspring

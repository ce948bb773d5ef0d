"""The generational loop, its checkpoints and its output directory.

Seeds (all derived with numpy's SeedSequence from the run seed S, so they
are independent streams and never depend on a worker):
  - lineage L's DEAP stream: a `random.Random(seed_for(S, LINEAGE, L))` of
    its own, seeded once, when the lineage starts; afterwards its state lives
    in the checkpoint.  Breeding draws from it alone, never from the
    process-wide `random`, which other threads (a Dask client's) draw from
    at any time (kbt/evolve/streams.py).
  - evaluation seed of lineage L in generation G: `seed_for(S, EVAL, L, G)`.
    Every individual of that generation is simulated on the same starting
    configurations (runs 0..sims-1 of that seed): a fair comparison between
    siblings, and identical trees get identical fitness, so caching fitness
    by canonical text within a generation changes nothing.  Under the
    `paper` and `islands` strategies elite keep the fitness they were given
    when first evaluated (the paper does not re-evaluate them); under `noise`
    they are re-evaluated on every generation's fresh seed and their fitness
    is the mean of all their evaluations.
  - the final re-evaluation: runs 0..final_runs-1 of `seed_for(S, FINAL)`,
    for the best individual of every lineage.

Lineages advance in lock-step: generation G of every lineage is bred (each
from its own saved `random` state), then all their evaluations go out as one
batch, which keeps many workers busy.  With `savings` (kbt/evolve/savings.py)
trees that never move get fitness 0 unsimulated and trees whose simplified
forms agree share one simulation; results are the same either way.

Strategies (`EvolveConfig.strategy`):
  - `paper`: Table 3 as the paper ran it.
  - `noise`: as `paper`, but survivors (the elite) are re-evaluated with each
    generation's fresh seed and carry the mean over all their evaluations.
  - `islands`: as `paper`, and every `migration_interval` generations the
    `migrants` best of lineage L replace the worst of lineage L+1 (a ring).

Every generation's outputs are rewritten atomically and, last, the
checkpoint: JSON with the configuration, each lineage's population (DSL text
and fitness), its `random` state and history, the hall of fame and the
generation number.  They are written while the next generation's first
evaluations run (its breeding only reads the committed state), always before
the generation is reported to `Progress.generation` and before anything of
the next one can fail or be interrupted; a file whose content has not
changed is not rewritten.  With several workers each evaluation goes out as
two tasks of half its runs, cut where the simulator's units of work allow
(kbt.sim.engine.units_of), so a generation's last evaluation does not run
alone; the fitness is the mean of the same per-run list either way.  A
resumed run reloads exactly the checkpoint's state, so it finishes exactly
as the uninterrupted run would have.  The final re-evaluation is
checkpointed lineage by lineage.
"""

from __future__ import annotations

import copy
import csv
import functools
import io
import json
import math
import random
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ..errors import KbtError, TreeError, UsageError
from ..format import format_tree
from ..io import write_atomic
from ..nodes import Node, tree_bytes
from ..parse import parse_tree
from .convert import NotInPrimitiveSet, from_node, text_of, to_node
from .evaluate import Evaluator, Interrupted, Started, Task, mean_fitness
from .operators import Individual, Variation, breed, new_individual
from .pset import TreeBudgetError, bt_depth, bt_size, probe_generators
from .savings import motionless_world, savings_key
from .streams import drawing_from

CHECKPOINT = "checkpoint.json"
HISTORY = "history.csv"
HALL_OF_FAME = "hall_of_fame.json"
BEST = "best.bt"
BEST_SIMPLIFIED = "best.simplified.bt"
FINAL = "final.json"
FORMAT = "kbt-evolve-checkpoint"
VERSION = 1

STRATEGIES = ("paper", "noise", "islands")
LINEAGE, EVAL, FINAL_STREAM = 0, 1, 2
HISTORY_COLUMNS = ("lineage", "generation", "max", "mean", "median", "min", "nodes_mean", "nodes_max",
                   "bytes_mean", "depth_max", "evaluations", "cached", "static", "merged", "simulations",
                   "saved", "wall_time", "elapsed")
TIMING_COLUMNS = ("wall_time", "elapsed")  # the only columns that differ between identical runs
# The columns that differ between a run with savings and the same run without.
SAVINGS_COLUMNS = ("evaluations", "static", "merged", "simulations", "saved")


def seed_for(*keys: int) -> int:
    """A 32-bit seed for the stream named by `keys` (run seed first)."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


def dumps(data) -> str:
    """JSON as every kbt evolve file holds it: never NaN or Infinity."""
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


@dataclass(frozen=True)
class EvolveConfig:
    generations: int = 200  # including the initial population (generation 0)
    population: int = 25
    lineages: int = 1
    final_runs: int = 200
    seed: int = 0
    hof_size: int = 10
    variation: Variation = field(default_factory=Variation)
    world: dict = field(default_factory=dict, compare=False, hash=False)  # World.to_dict()
    command: str = ""
    strategy: str = "paper"
    migration_interval: int = 5  # islands: generations between migrations
    migrants: int = 1  # islands: individuals each lineage sends
    savings: bool = True  # exact savings (kbt/evolve/savings.py)
    max_simulations: int = 0  # 0: no budget; else no generation starts that could exceed it

    @property
    def sims(self) -> int:
        """Simulations per fitness evaluation: the world's `runs` (paper: 10)."""
        return int(self.world.get("runs", 10))

    def check(self) -> None:
        v = self.variation
        problems = []
        for name, value, lo in (("--generations", self.generations, 1), ("--population", self.population, 2),
                                ("--lineages", self.lineages, 1),
                                ("--final-runs", self.final_runs, 0), ("--seed", self.seed, 0),
                                ("--hof-size", self.hof_size, 1), ("--elite", v.elite, 0),
                                ("--tournament", v.tournament, 1), ("--max-depth", v.max_depth, 1),
                                ("--init-min-depth", v.init_min_depth, 1),
                                ("--subtree-min-depth", v.subtree_min_depth, 1),
                                ("--migration-interval", self.migration_interval, 1),
                                ("--migrants", self.migrants, 1), ("--max-simulations", self.max_simulations, 0)):
            if value < lo:
                problems.append(f"{name} must be at least {lo}, got {value}")
        if v.elite >= self.population:
            problems.append(f"--elite {v.elite} leaves no offspring in a population of {self.population}")
        for name, p in (("--crossover", v.crossover), ("--mut-subtree", v.mut_subtree),
                        ("--mut-shrink", v.mut_shrink), ("--mut-node", v.mut_node),
                        ("--mut-ephemeral", v.mut_ephemeral)):
            if not 0.0 <= p <= 1.0:
                problems.append(f"{name} is a probability in 0..1, got {p}")
        for what, lo, hi in (("init", v.init_min_depth, v.init_max_depth),
                             ("subtree", v.subtree_min_depth, v.subtree_max_depth)):
            if hi < lo:
                problems.append(f"--{what}-max-depth {hi} is below --{what}-min-depth {lo}")
            if hi > v.max_depth:
                problems.append(f"--{what}-max-depth {hi} exceeds --max-depth {v.max_depth}")
        if self.strategy not in STRATEGIES:
            problems.append(f"--strategy {self.strategy!r}: choose one of {', '.join(STRATEGIES)}")
        if self.strategy == "islands":
            if self.lineages < 2:
                problems.append(f"--strategy islands needs at least 2 lineages, got --lineages {self.lineages}")
            if self.migrants > self.population - v.elite:
                problems.append(f"--migrants {self.migrants} would replace elite: at most "
                                f"{self.population - v.elite} in a population of {self.population} "
                                f"with --elite {v.elite}")
        if self.max_simulations and self.max_simulations < self.lineages * self.population * self.sims:
            problems.append(f"--max-simulations {self.max_simulations} does not cover generation 0 "
                            f"({self.lineages * self.population * self.sims} simulations)")
        if problems:
            raise UsageError("; ".join(problems))
        try:
            probe_generators(v)
        except TreeBudgetError as err:
            raise UsageError(str(err)) from None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["variation"] = asdict(self.variation)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> EvolveConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown configuration keys {unknown}")
        d = dict(d)
        d["variation"] = Variation(**d.get("variation", {}))
        return cls(**d)

    def worst_generation(self) -> int:
        """The most simulations one generation after the first can use."""
        per = self.population if self.strategy == "noise" else self.population - self.variation.elite
        return self.lineages * per * self.sims


@dataclass
class Lineage:
    index: int
    rng: tuple  # the lineage's stream's getstate() after its last breeding
    population: list[Individual]
    history: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class Best:
    tree: str
    fitness: float
    lineage: int
    generation: int

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Plan:
    """One generation's evaluations, as `Evolution._tasks` sets them going."""

    tasks: dict[tuple, Task] = field(default_factory=dict)  # task key -> the evaluation (runs 0..sims-1)
    keys: dict[tuple[str, int], tuple | None] = field(default_factory=dict)  # (text, seed) -> task key
    wanted: list[list[tuple[int, tuple[str, int]]]] = field(default_factory=list)  # per lineage
    counts: list[dict] = field(default_factory=list)  # per lineage
    parts: list[Task] = field(default_factory=list)  # what the evaluator runs, in order
    part_keys: list[tuple] = field(default_factory=list)  # the task key of each part


class Progress:
    """What the loop tells its caller; the CLI draws a progress bar from it."""

    def begin(self, generations: int, done: int, lineages: int) -> None: ...

    def evaluated(self, done: int, total: int) -> None: ...

    def generation(self, generation: int, best: float, mean: float, evaluations: int) -> None: ...

    def final(self, done: int, total: int) -> None: ...


def sem(runs: list[float]) -> float:
    """Standard error of the mean (sample sd / sqrt(n)); 0 for fewer than two runs."""
    return statistics.stdev(runs) / math.sqrt(len(runs)) if len(runs) > 1 else 0.0


class Evolution:
    """One run: K lineages of the paper's GP, then the final re-evaluation."""

    def __init__(self, config: EvolveConfig, out_dir: str | Path, evaluator: Evaluator,
                 progress: Progress | None = None, should_stop: Callable[[], int] | None = None):
        config.check()
        self.config = config
        self.out = Path(out_dir)
        self.evaluator = evaluator
        self.progress = progress or Progress()
        # should_stop() returns 0 to go on, or the exit code to stop with.
        self.should_stop = should_stop or (lambda: 0)
        self.generation = -1  # last complete generation
        self.lineages: list[Lineage] = []
        self.hall_of_fame: list[Best] = []
        self.elapsed = 0.0
        self.evaluations = 0
        # The final re-evaluation: None before it starts; while running
        # {"seed", "runs", "lineages": [entries so far]}; complete when it also
        # has the overall best's fields ("tree", "mean", ...).
        self.final: dict | None = None
        self.static_ok = config.savings and motionless_world(config.world)
        self.resume_command = ""  # what the interruption message tells to run (default: kbt evolve --resume)
        # Speed only, never results:
        self._unwritten: tuple | None = None  # a committed generation whose outputs are not written yet
        self._texts: dict[int, tuple[Individual, str]] = {}  # id -> (individual, text_of(individual))
        self._cut: int | None = None  # where `_split` cuts an evaluation's runs (0: never)
        self._written: dict[str, str] = {}  # file name -> the content this process last wrote to it
        self._csv: tuple[list[dict], str] = ([], "")  # history rows and their CSV lines

    # ------------------------------------------------------------------ running

    @property
    def simulations(self) -> int:
        """Simulations run during evolution (the final re-evaluation not counted)."""
        return sum(int(r["simulations"]) for lin in self.lineages for r in lin.history)

    @property
    def evolved(self) -> bool:
        """No further generation: the last one is done, or the next could exceed the budget."""
        cfg = self.config
        if self.generation >= cfg.generations - 1:
            return True
        return bool(cfg.max_simulations and self.generation >= 0
                    and self.simulations + cfg.worst_generation() > cfg.max_simulations)

    @property
    def final_complete(self) -> bool:
        return self.final is not None and "tree" in self.final

    @property
    def done(self) -> bool:
        return self.evolved and (self.final_complete or self.config.final_runs == 0)

    def run(self) -> dict:
        """Run (or continue) to the end; returns the summary."""
        self.out.mkdir(parents=True, exist_ok=True)
        if self.generation < 0:
            # The configuration alone: a run stopped before its first
            # generation completes can still be resumed.
            write_atomic(self.out / CHECKPOINT, dumps(self.checkpoint()))
        self.progress.begin(self.config.generations, self.generation + 1, self.config.lineages)
        try:
            while not self.evolved:
                self._check_stop()
                self._step()
        finally:
            self._flush()
        if not self.done:
            self._check_stop()
            self.reevaluate(self.config.final_runs)
        self._write_outputs()
        return self.summary()

    def _check_stop(self) -> None:
        code = self.should_stop()
        if code:
            raise self._interrupted(code)

    def _interrupted(self, code: int) -> Interrupted:
        if self.evolved and self.generation >= 0:
            where = "during the final re-evaluation"
        elif self.generation >= 0:
            where = f"after generation {self.generation}"
        else:
            where = "before the first generation was complete"
        again = self.resume_command or f"kbt evolve --resume {self.out}"
        return Interrupted(f"kbt evolve: interrupted {where}; the checkpoint in {self.out} is intact; "
                           f"continue with: {again}", code)

    def _map(self, tasks: list[Task], report: Callable[[int, int], None]) -> list[list[float]]:
        return self._wait(self.evaluator.start(tasks), report, len(tasks))

    def _wait(self, started: Started, report: Callable[[int, int], None], total: int) -> list[list[float]]:
        try:
            return started.wait(lambda: bool(self.should_stop()), lambda n: report(n, total))
        except Interrupted:
            raise self._interrupted(self.should_stop() or 130) from None

    def _breed(self, g: int) -> list[tuple[list[Individual], tuple]]:
        cfg, v = self.config, self.config.variation
        bred = []
        for li in range(cfg.lineages):
            self._check_stop()
            # The lineage's own stream, never the process-wide one (kbt/evolve/streams.py).
            rng = random.Random()
            if g == 0:
                rng.seed(seed_for(cfg.seed, LINEAGE, li))  # the one place a lineage's stream is seeded
            else:
                rng.setstate(self.lineages[li].rng)
            try:
                with drawing_from(rng):
                    if g == 0:
                        pop = [new_individual(v) for _ in range(cfg.population)]
                    else:
                        pop = breed(self.lineages[li].population, v)
            except TreeBudgetError as err:
                raise UsageError(str(err)) from None
            for ind in pop:
                if not ind.fitness.valid:
                    ind.evals = []
            bred.append((pop, rng.getstate()))
        return bred

    def _step(self) -> None:
        cfg = self.config
        g = self.generation + 1
        t0 = time.perf_counter()
        # Breed, then set the evaluations going task by task; while the
        # workers simulate, write the previous generation's outputs (before
        # anything of this generation can fail or be interrupted).
        plan = _Plan()
        try:
            bred = self._breed(g)
            started = self.evaluator.start(self._tasks(g, bred, plan))
        except BaseException:
            self._flush()
            raise
        try:
            self._flush()
        except BaseException:
            started.cancel()
            raise
        n, parts = len(plan.tasks), max(len(plan.parts), 1)  # progress in whole evaluations
        done = self._wait(started, lambda d, _: self.progress.evaluated(d * n // parts, n), n)
        _check_finite(plan.parts, done)
        runs: dict[tuple, list[float]] = {key: [] for key in plan.tasks}
        for key, part in zip(plan.part_keys, done):
            runs[key].extend(part)  # a task's parts are consecutive and in run order
        by_key = {key: mean_fitness(runs[key]) for key in plan.tasks}
        results = {tk: (by_key[k] if k is not None else 0.0) for tk, k in plan.keys.items()}

        wall = time.perf_counter() - t0
        elapsed = self.elapsed + wall
        lineages, new_best = [], []
        for li, ((pop, rng), need, count) in enumerate(zip(bred, plan.wanted, plan.counts)):
            for j, key in need:
                ind = pop[j]
                ind.evals = [*ind.evals, results[key]]
                ind.fitness.values = (statistics.fmean(ind.evals) if len(ind.evals) > 1 else ind.evals[0],)
                if len(ind.evals) == 1:
                    ind.born = g
                    new_best.append(Best(key[0], results[key], li, g))
            history = list(self.lineages[li].history) if g else []
            unique = len({key for _, key in need})
            history.append(self._stats(li, g, pop, unique, len(need) - unique, count, wall, elapsed))
            lineages.append(Lineage(li, rng, pop, history))
        if cfg.strategy == "islands" and g > 0 and g % cfg.migration_interval == 0:
            _migrate([lin.population for lin in lineages], cfg.migrants)

        # Commit the generation; its outputs are written by `_flush`.
        self.lineages, self.generation, self.elapsed = lineages, g, elapsed
        self.evaluations += len(plan.tasks)
        self._update_hall_of_fame(new_best)
        self._texts = {id(ind): self._texts[id(ind)] for lin in lineages for ind in lin.population
                       if id(ind) in self._texts}
        fits = [ind.fitness.values[0] for lin in lineages for ind in lin.population]
        self._unwritten = (g, max(fits), statistics.fmean(fits), len(plan.tasks))

    def _flush(self) -> None:
        """Write the outputs of the last generation and report it, unless done already."""
        pending, self._unwritten = self._unwritten, None
        if pending is not None:
            self._write_outputs()
            self.progress.generation(*pending)

    def _tasks(self, g: int, bred: list[tuple[list[Individual], tuple]], plan: _Plan) -> Iterator[Task]:
        """Generation g's evaluation tasks for one batch of all lineages, recorded in `plan` as they go.

        Identical (text, seed) pairs run once; with savings, so do trees with
        one savings key, and trees that never move are not simulated at all.
        """
        cfg = self.config
        for li, (pop, _) in enumerate(bred):
            seed = seed_for(cfg.seed, EVAL, li, g)
            need: list[tuple[int, tuple[str, int]]] = []
            count = {"static": 0, "merged": 0, "sims": 0}
            plan.wanted.append(need)
            plan.counts.append(count)
            for j, ind in enumerate(pop):
                if ind.fitness.valid and cfg.strategy != "noise":
                    continue
                node = to_node(ind)
                text = self._text(ind, node)
                need.append((j, (text, seed)))
                if (text, seed) in plan.keys:
                    continue
                key: tuple | None = (text, seed)
                if cfg.savings:
                    skey = savings_key(text, node)
                    if skey is None and self.static_ok:
                        count["static"] += 1
                        key = None
                    elif skey is not None:
                        key = ("savings", skey, seed)
                        if key in plan.tasks:
                            count["merged"] += 1
                plan.keys[(text, seed)] = key
                if key is not None and key not in plan.tasks:
                    plan.tasks[key] = task = Task(text, seed, 0, cfg.sims)
                    count["sims"] += 1
                    for part in self._split(task):
                        plan.parts.append(part)
                        plan.part_keys.append(key)
                        yield part

    def _split(self, task: Task) -> list[Task]:
        """One evaluation as the tasks the evaluator runs: with several workers, two halves
        (cut where the simulator's units of work allow: the runs' results do not change), so
        that a generation's last evaluation does not run alone."""
        if self.evaluator.workers < 2:
            return [task]
        if self._cut is None:
            from ..sim import World
            from ..sim.engine import units_of

            sims = self.config.sims
            cuts = sorted({min(u) for u in units_of(World.from_dict(self.config.world), range(sims))} - {0})
            cuts = [c for c in cuts if 0 < c < sims]
            self._cut = min(cuts, key=lambda c: abs(2 * c - sims)) if cuts else 0
        if not self._cut or task.stop - task.start != self.config.sims:
            return [task]
        return [replace(task, stop=task.start + self._cut), replace(task, start=task.start + self._cut)]

    def _text(self, ind: Individual, node: Node | None = None) -> str:
        """`text_of(ind)`, remembered for the individuals of the current populations (never changed in place)."""
        hit = self._texts.get(id(ind))
        if hit is not None and hit[0] is ind:
            return hit[1]
        text = text_of(ind) if node is None else format_tree(node, compact=True).rstrip("\n")
        self._texts[id(ind)] = (ind, text)
        return text

    def _stats(self, li: int, g: int, pop: list[Individual], unique: int, cached: int, count: dict,
               wall: float, elapsed: float) -> dict:
        fits = [ind.fitness.values[0] for ind in pop]
        sizes = [bt_size(ind) for ind in pop]
        sims = self.config.sims
        return {
            "lineage": li, "generation": g,
            "max": max(fits), "mean": statistics.fmean(fits), "median": statistics.median(fits),
            "min": min(fits),
            "nodes_mean": statistics.fmean(sizes), "nodes_max": max(sizes),
            "bytes_mean": statistics.fmean(tree_bytes(to_node(ind)) for ind in pop),
            "depth_max": max(bt_depth(ind) for ind in pop),
            "evaluations": count["sims"], "cached": cached, "static": count["static"],
            "merged": count["merged"], "simulations": count["sims"] * sims,
            "saved": (count["static"] + count["merged"]) * sims,
            "wall_time": round(wall, 3), "elapsed": round(elapsed, 3),
        }

    def _update_hall_of_fame(self, candidates: list[Best]) -> None:
        # A tree keeps its first fitness: a later, luckier re-evaluation of the
        # same text would only add selection bias.
        seen = {b.tree for b in self.hall_of_fame}
        merged = list(self.hall_of_fame)
        for b in candidates:
            if b.tree not in seen:
                seen.add(b.tree)
                merged.append(b)
        merged.sort(key=lambda b: -b.fitness)  # stable: ties keep the earlier
        self.hall_of_fame = merged[: self.config.hof_size]

    def lineage_best(self, lin: Lineage) -> Best:
        """The fittest individual of one lineage's current population (ties: the first)."""
        best = None
        for ind in lin.population:
            f = ind.fitness.values[0]
            if best is None or f > best.fitness:
                best = Best(self._text(ind), f, lin.index, ind.born)
        assert best is not None
        return best

    def best(self) -> Best:
        """The fittest individual of the current populations (ties: lowest lineage, then position)."""
        best = None
        for lin in self.lineages:
            b = self.lineage_best(lin)
            if best is None or b.fitness > best.fitness:
                best = b
        assert best is not None
        return best

    def reevaluate(self, runs: int) -> None:
        """The final re-evaluation: every lineage's best over `runs` simulations, one lineage at a
        time, checkpointed after each; entries already done with `runs` simulations are kept."""
        cfg = self.config
        seed = seed_for(cfg.seed, FINAL_STREAM)
        old = self.final or {}
        entries = [e for e in old.get("lineages", []) if e["runs"] == runs and e["seed"] == seed]
        known = {e["tree"]: e["fitness"] for e in entries}
        if old.get("tree") and old.get("runs") == runs and old.get("seed") == seed:
            known.setdefault(old["tree"], old["fitness"])  # a run from before per-lineage finals
        done = {e["lineage"] for e in entries}
        self.final = {"seed": seed, "runs": runs, "lineages": entries}
        # The simulator runs whole batches of `world.batch` runs: one task a batch.
        step = int(cfg.world.get("batch", 10))
        for lin in self.lineages:
            if lin.index in done:
                continue
            self._check_stop()
            best = self.lineage_best(lin)
            if best.tree in known:
                values = known[best.tree]
            else:
                tasks = [Task(best.tree, seed, i, min(i + step, runs)) for i in range(0, runs, step)]
                t0 = time.perf_counter()
                chunks = self._map(tasks, self.progress.final)
                _check_finite(tasks, chunks)
                values = [f for chunk in chunks for f in chunk]
                self.elapsed += time.perf_counter() - t0
                known[best.tree] = values
            entries.append(_final_entry(best, seed, runs, values))
            entries.sort(key=lambda e: e["lineage"])
            write_atomic(self.out / CHECKPOINT, dumps(self.checkpoint()))
        overall = self.best()
        top = next(e for e in entries if e["lineage"] == overall.lineage)
        self.final = {**top, "lineages": entries}
        self._write_outputs()

    # ------------------------------------------------------------------ outputs

    def summary(self) -> dict:
        best = self.best()
        out = {"run_dir": str(self.out), "generations": self.generation + 1, "lineages": self.config.lineages,
               "strategy": self.config.strategy, "best": best.as_dict(), "evaluations": self.evaluations,
               "simulations": self.simulations,
               "saved": sum(int(r["saved"]) for lin in self.lineages for r in lin.history),
               "elapsed": round(self.elapsed, 3)}
        if self.final_complete:
            out["final"] = {k: self.final[k] for k in ("mean", "std", "sem", "runs", "seed") if k in self.final}
            if "lineages" in self.final:
                out["final_lineages"] = [{k: e[k] for k in ("lineage", "tree", "evolution_fitness",
                                                            "generation", "mean", "std", "sem")}
                                         for e in self.final["lineages"]]
        return out

    def _write_outputs(self) -> None:
        # Derived files first, the checkpoint last: if we die in between, the
        # checkpoint is one generation behind and resuming redoes (identically)
        # what the other files already show.
        self._write(HISTORY, self.history_csv())
        self._write(HALL_OF_FAME, dumps([b.as_dict() for b in self.hall_of_fame]))
        self._write(BEST, self.best_text())
        self._write(BEST_SIMPLIFIED, self.simplified_text())
        if self.final_complete:
            self._write(FINAL, dumps(self.final))
        self._write(CHECKPOINT, dumps(self.checkpoint()))

    def _write(self, name: str, text: str) -> None:
        """Write one output atomically, unless this process last wrote it with this very content."""
        path = self.out / name
        if self._written.get(name) == text and path.exists():
            return
        write_atomic(path, text)
        self._written[name] = text

    def history_csv(self) -> str:
        rows = sorted((r for lin in self.lineages for r in lin.history),
                      key=lambda r: (r["generation"], r["lineage"]))
        # Rows only ever join at the end: format only those not formatted before.
        old, text = self._csv
        n = len(old)
        if not (n <= len(rows) and all(a is b for a, b in zip(old, rows))):
            n, text = 0, ""
        buf = io.StringIO()
        w = csv.DictWriter(buf, HISTORY_COLUMNS, lineterminator="\n")
        if not n:
            w.writeheader()
        w.writerows(rows[n:])
        text += buf.getvalue()
        self._csv = (rows, text)
        return text

    def _header(self, best: Best, what: str) -> list[str]:
        cfg = self.config
        how = f"mean of {cfg.sims} simulations during evolution"
        if cfg.strategy == "noise":
            how = f"mean of {cfg.sims}-simulation evaluations during evolution, averaged over every evaluation"
        lines = [f"kbt evolve: {what}, lineage {best.lineage}, generation {best.generation}",
                 f"fitness {best.fitness:.6g} ({how})"]
        if self.final_complete and self.final["tree"] == best.tree:
            lines.append(f"re-evaluated: {self.final['mean']:.6g} mean over {self.final['runs']} "
                         f"simulations (sd {self.final['std']:.3g})")
        lines.append(f"seed {cfg.seed}, strategy {cfg.strategy}, {self.generation + 1} of {cfg.generations} "
                     f"generations, {cfg.lineages} lineage(s)")
        if cfg.command:
            lines.append(f"command: {cfg.command}")
        return ["# " + header_safe(line) for line in lines]

    def best_text(self) -> str:
        best = self.best()
        what = "fittest individual" if self.done else "fittest individual so far"
        return "\n".join(self._header(best, what)) + "\n" + _formatted(best.tree)

    def simplified_text(self) -> str:
        best = self.best()
        what = "fittest individual" if self.done else "fittest individual so far"
        head = self._header(best, f"{what}, simplified by kbt simplify")
        return "\n".join(head) + "\n" + _formatted_simplified(best.tree)

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> dict:
        noise = self.config.strategy == "noise"
        return {
            "format": FORMAT, "version": VERSION,
            "config": self.config.to_dict(),
            "generation": self.generation,
            "elapsed": self.elapsed,
            "evaluations": self.evaluations,
            "lineages": [{
                "index": lin.index,
                "rng": _rng_to_json(lin.rng),
                "population": [{"tree": self._text(ind), "fitness": ind.fitness.values[0], "born": ind.born,
                                **({"evals": list(ind.evals)} if noise else {})}
                               for ind in lin.population],
                "history": lin.history,
            } for lin in self.lineages],
            "hall_of_fame": [b.as_dict() for b in self.hall_of_fame],
            "final": self.final,
        }

    @classmethod
    def resume(cls, out_dir: str | Path, evaluator: Evaluator, progress: Progress | None = None,
               should_stop: Callable[[], int] | None = None) -> Evolution:
        from .schema import load_checkpoint

        path = Path(out_dir) / CHECKPOINT
        data = load_checkpoint(path)  # validated against the schema: the rest cannot fail on types
        config = EvolveConfig.from_dict(data["config"])
        try:
            ev = cls(config, out_dir, evaluator, progress, should_stop)
        except UsageError as err:
            raise UsageError(f"{path}: config: {err}") from None
        ev.generation = data["generation"]
        ev.elapsed = float(data["elapsed"])
        ev.evaluations = data["evaluations"]
        ev.lineages = [Lineage(d["index"], _rng_from_json(d["rng"]),
                               [_individual(p, path, li, j) for j, p in enumerate(d["population"])],
                               list(d["history"])) for li, d in enumerate(data["lineages"])]
        ev.hall_of_fame = [Best(**b) for b in data["hall_of_fame"]]
        ev.final = data["final"]
        return ev


@functools.lru_cache(maxsize=16)
def _formatted(text: str) -> str:
    """The tree `text` as `kbt fmt` writes it (best.bt's body)."""
    return format_tree(parse_tree(text))


@functools.lru_cache(maxsize=16)
def _formatted_simplified(text: str) -> str:
    """The tree `text` simplified, as `kbt fmt` writes it (best.simplified.bt's body)."""
    from ..simplify import simplify

    return format_tree(simplify(parse_tree(text)))


def _check_finite(tasks, results) -> None:
    """Fitness values are finite numbers; anything else is a broken simulator, never saved."""
    for task, runs in zip(tasks, results):
        for i, f in zip(range(task.start, task.stop), runs):
            if not (isinstance(f, float | int) and math.isfinite(f)):
                raise KbtError(f"kbt evolve: the simulator returned fitness {f!r} for run {i} of seed "
                               f"{task.seed} of tree {task.text[:80]}; nothing of this generation was saved")


def _final_entry(best: Best, seed: int, runs: int, values: list[float]) -> dict:
    return {"lineage": best.lineage, "tree": best.tree, "generation": best.generation,
            "evolution_fitness": best.fitness, "seed": seed, "runs": runs,
            "mean": mean_fitness(values) if values else 0.0,
            "std": statistics.pstdev(values) if values else 0.0, "sem": sem(values), "fitness": values}


def _migrate(pops: list[list[Individual]], k: int) -> None:
    """Ring migration: the k best of each population replace the k worst of the next (in place)."""
    def order(pop):  # best first, ties by position
        return sorted(range(len(pop)), key=lambda j: -pop[j].fitness.values[0])

    emigrants = [[copy.deepcopy(pop[j]) for j in order(pop)[:k]] for pop in pops]
    for i, pop in enumerate(pops):
        worst = order(pop)[::-1][:k]
        for j, ind in zip(sorted(worst), emigrants[i - 1]):
            pop[j] = ind


def header_safe(text: str) -> str:
    """One header line: line breaks and other unprintable characters escaped (\\n, \\x0c, \\u2028)."""
    out = []
    for c in text:
        if c.isprintable() or c == " ":
            out.append(c)
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif c == "\r":
            out.append("\\r")
        else:
            out.append(f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")
    return "".join(out)


def _individual(entry: dict, source: Path, lineage: int, index: int) -> Individual:
    where = f"{source}: lineage {lineage}, individual {index}"
    try:
        ind = Individual(from_node(parse_tree(entry["tree"], where)))
    except TreeError as err:
        p = err.problems[0]
        raise UsageError(f"{where}: invalid tree: {p.message} (column {p.col} of its text)") from None
    except NotInPrimitiveSet as err:
        raise UsageError(f"{where}: tree outside the evolved primitive set: {err}") from None
    ind.fitness.values = (float(entry["fitness"]),)
    ind.born = entry["born"]
    ind.evals = [float(x) for x in entry.get("evals", [entry["fitness"]])]
    return ind


def _rng_to_json(state: tuple) -> list:
    version, internal, gauss = state
    return [version, list(internal), gauss]


def _rng_from_json(data: list) -> tuple:
    version, internal, gauss = data
    return (int(version), tuple(int(x) for x in internal), gauss)

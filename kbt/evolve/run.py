"""The generational loop, its checkpoints and its output directory.

Seeds (all derived with numpy's SeedSequence from the run seed S, so they
are independent streams and never depend on a worker):
  - lineage L's DEAP stream: `random.seed(seed_for(S, LINEAGE, L))`, once, when
    the lineage starts; afterwards its state lives in the checkpoint.
  - evaluation seed of lineage L in generation G: `seed_for(S, EVAL, L, G)`.
    Every individual of that generation is simulated on the same starting
    configurations (runs 0..sims-1 of that seed): a fair comparison between
    siblings, and identical trees get identical fitness, so caching fitness
    by canonical text within a generation changes nothing.  Elite keep the
    fitness they were given when first evaluated (the paper does not
    re-evaluate them).
  - the final re-evaluation: runs 0..final_runs-1 of `seed_for(S, FINAL)`.

Lineages advance in lock-step: generation G of every lineage is bred (each
from its own saved `random` state), then all their evaluations go out as one
batch, which keeps many workers busy.

Every generation ends with the outputs rewritten atomically and, last, the
checkpoint: JSON with the configuration, each lineage's population (DSL text
and fitness), its `random` state and history, the hall of fame and the
generation number.  A resumed run reloads exactly that state, so it finishes
exactly as the uninterrupted run would have.
"""

from __future__ import annotations

import csv
import io
import json
import random
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io import read_file, write_atomic
from ..nodes import tree_bytes
from ..parse import parse_tree
from .convert import from_node, text_of, to_node
from .evaluate import Evaluator, Interrupted, Task, mean_fitness
from .operators import Individual, Variation, breed, new_individual
from .pset import bt_depth, bt_size

CHECKPOINT = "checkpoint.json"
HISTORY = "history.csv"
HALL_OF_FAME = "hall_of_fame.json"
BEST = "best.bt"
BEST_SIMPLIFIED = "best.simplified.bt"
FINAL = "final.json"
FORMAT = "kbt-evolve-checkpoint"
VERSION = 1

LINEAGE, EVAL, FINAL_STREAM = 0, 1, 2
HISTORY_COLUMNS = ("lineage", "generation", "max", "mean", "median", "min", "nodes_mean", "nodes_max",
                   "bytes_mean", "depth_max", "evaluations", "cached", "simulations", "wall_time", "elapsed")
TIMING_COLUMNS = ("wall_time", "elapsed")  # the only columns that differ between identical runs


def seed_for(*keys: int) -> int:
    """A 32-bit seed for the stream named by `keys` (run seed first)."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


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
                                ("--subtree-min-depth", v.subtree_min_depth, 1)):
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
        if problems:
            raise UsageError("; ".join(problems))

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


@dataclass
class Lineage:
    index: int
    rng: tuple  # random.getstate() after this lineage's last breeding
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


class Progress:
    """What the loop tells its caller; the CLI draws a progress bar from it."""

    def begin(self, generations: int, done: int, lineages: int) -> None: ...

    def evaluated(self, done: int, total: int) -> None: ...

    def generation(self, generation: int, best: float, mean: float, evaluations: int) -> None: ...

    def final(self, done: int, total: int) -> None: ...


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
        self.world_json = json.dumps(config.world, sort_keys=True)
        self.generation = -1  # last complete generation
        self.lineages: list[Lineage] = []
        self.hall_of_fame: list[Best] = []
        self.elapsed = 0.0
        self.evaluations = 0
        self.final: dict | None = None

    # ------------------------------------------------------------------ running

    @property
    def done(self) -> bool:
        return self.generation == self.config.generations - 1 and (
            self.final is not None or self.config.final_runs == 0)

    def run(self) -> dict:
        """Run (or continue) to the end; returns the summary."""
        self.out.mkdir(parents=True, exist_ok=True)
        if self.generation < 0:
            # The configuration alone: a run stopped before its first
            # generation completes can still be resumed.
            write_atomic(self.out / CHECKPOINT, json.dumps(self.checkpoint(), indent=1) + "\n")
        self.progress.begin(self.config.generations, self.generation + 1, self.config.lineages)
        while self.generation < self.config.generations - 1:
            self._check_stop()
            self._step()
        if not self.done:
            self._check_stop()
            self._final()
        self._write_outputs()
        return self.summary()

    def _check_stop(self) -> None:
        code = self.should_stop()
        if code:
            raise self._interrupted(code)

    def _interrupted(self, code: int) -> Interrupted:
        where = (f"after generation {self.generation}" if self.generation >= 0
                 else "before the first generation was complete")
        return Interrupted(f"kbt evolve: interrupted {where}; the checkpoint in {self.out} is intact; "
                           f"continue with: kbt evolve --resume {self.out}", code)

    def _map(self, tasks: list[Task], report: Callable[[int, int], None]) -> list[list[float]]:
        try:
            return self.evaluator.map(tasks, lambda: bool(self.should_stop()),
                                      lambda n: report(n, len(tasks)))
        except Interrupted:
            raise self._interrupted(self.should_stop() or 130) from None

    def _step(self) -> None:
        cfg, v = self.config, self.config.variation
        g = self.generation + 1
        t0 = time.perf_counter()
        bred: list[tuple[list[Individual], tuple]] = []
        for li in range(cfg.lineages):
            if g == 0:
                # The one place a lineage's DEAP stream is seeded.
                random.seed(seed_for(cfg.seed, LINEAGE, li))
                pop = [new_individual(v) for _ in range(cfg.population)]
            else:
                lineage = self.lineages[li]
                random.setstate(lineage.rng)
                pop = breed(lineage.population, v)
            bred.append((pop, random.getstate()))

        # One batch for all lineages; identical (text, seed) pairs run once.
        tasks: dict[tuple[str, int], Task] = {}
        wanted: list[list[tuple[int, tuple[str, int]]]] = []
        for li, (pop, _) in enumerate(bred):
            seed = seed_for(cfg.seed, EVAL, li, g)
            need = []
            for j, ind in enumerate(pop):
                if not ind.fitness.valid:
                    key = (text_of(ind), seed)
                    tasks.setdefault(key, Task(key[0], seed, 0, cfg.sims))
                    need.append((j, key))
            wanted.append(need)
        results = {key: mean_fitness(runs)
                   for key, runs in zip(tasks, self._map(list(tasks.values()), self.progress.evaluated))}

        wall = time.perf_counter() - t0
        elapsed = self.elapsed + wall
        lineages, new_best = [], []
        for li, ((pop, rng), need) in enumerate(zip(bred, wanted)):
            for j, key in need:
                pop[j].fitness.values = (results[key],)
                pop[j].born = g
                new_best.append(Best(key[0], results[key], li, g))
            history = list(self.lineages[li].history) if g else []
            unique = len({key for _, key in need})
            history.append(self._stats(li, g, pop, unique, len(need) - unique, wall, elapsed))
            lineages.append(Lineage(li, rng, pop, history))

        # Commit the generation.
        self.lineages, self.generation, self.elapsed = lineages, g, elapsed
        self.evaluations += len(tasks)
        self._update_hall_of_fame(new_best)
        self._write_outputs()
        fits = [ind.fitness.values[0] for lin in lineages for ind in lin.population]
        self.progress.generation(g, max(fits), statistics.fmean(fits), len(tasks))

    def _stats(self, li: int, g: int, pop: list[Individual], unique: int, cached: int,
               wall: float, elapsed: float) -> dict:
        fits = [ind.fitness.values[0] for ind in pop]
        sizes = [bt_size(ind) for ind in pop]
        return {
            "lineage": li, "generation": g,
            "max": max(fits), "mean": statistics.fmean(fits), "median": statistics.median(fits),
            "min": min(fits),
            "nodes_mean": statistics.fmean(sizes), "nodes_max": max(sizes),
            "bytes_mean": statistics.fmean(tree_bytes(to_node(ind)) for ind in pop),
            "depth_max": max(bt_depth(ind) for ind in pop),
            "evaluations": unique, "cached": cached, "simulations": unique * self.config.sims,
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

    def best(self) -> Best:
        """The fittest individual of the current populations (ties: lowest lineage, then position)."""
        best = None
        for lin in self.lineages:
            for ind in lin.population:
                f = ind.fitness.values[0]
                if best is None or f > best.fitness:
                    best = Best(text_of(ind), f, lin.index, ind.born)
        assert best is not None
        return best

    def _final(self) -> None:
        cfg = self.config
        best = self.best()
        seed = seed_for(cfg.seed, FINAL_STREAM)
        # The simulator runs whole batches of `world.batch` runs: one task a batch.
        step = int(cfg.world.get("batch", 10))
        tasks = [Task(best.tree, seed, i, min(i + step, cfg.final_runs))
                 for i in range(0, cfg.final_runs, step)]
        t0 = time.perf_counter()
        runs = [f for chunk in self._map(tasks, self.progress.final) for f in chunk]
        self.elapsed += time.perf_counter() - t0
        self.final = {
            "tree": best.tree, "lineage": best.lineage, "generation": best.generation,
            "evolution_fitness": best.fitness, "seed": seed, "runs": cfg.final_runs,
            "mean": mean_fitness(runs),
            "std": statistics.pstdev(runs), "fitness": runs,
        }
        self._write_outputs()

    # ------------------------------------------------------------------ outputs

    def summary(self) -> dict:
        best = self.best()
        out = {"run_dir": str(self.out), "generations": self.generation + 1, "lineages": self.config.lineages,
               "best": best.as_dict(), "evaluations": self.evaluations, "elapsed": round(self.elapsed, 3)}
        if self.final is not None:
            out["final"] = {k: self.final[k] for k in ("mean", "std", "runs", "seed")}
        return out

    def _write_outputs(self) -> None:
        # Derived files first, the checkpoint last: if we die in between, the
        # checkpoint is one generation behind and resuming redoes (identically)
        # what the other files already show.
        write_atomic(self.out / HISTORY, self.history_csv())
        hof = [b.as_dict() for b in self.hall_of_fame]
        write_atomic(self.out / HALL_OF_FAME, json.dumps(hof, indent=1) + "\n")
        write_atomic(self.out / BEST, self.best_text())
        write_atomic(self.out / BEST_SIMPLIFIED, self.simplified_text())
        if self.final is not None:
            write_atomic(self.out / FINAL, json.dumps(self.final, indent=1) + "\n")
        write_atomic(self.out / CHECKPOINT, json.dumps(self.checkpoint(), indent=1) + "\n")

    def history_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, HISTORY_COLUMNS, lineterminator="\n")
        w.writeheader()
        rows = sorted((r for lin in self.lineages for r in lin.history),
                      key=lambda r: (r["generation"], r["lineage"]))
        w.writerows(rows)
        return buf.getvalue()

    def _header(self, best: Best, what: str) -> list[str]:
        cfg = self.config
        lines = [f"# kbt evolve: {what}, lineage {best.lineage}, generation {best.generation}",
                 f"# fitness {best.fitness:.6g} (mean of {cfg.sims} simulations during evolution)"]
        if self.final is not None and self.final["tree"] == best.tree:
            lines.append(f"# re-evaluated: {self.final['mean']:.6g} mean over {self.final['runs']} "
                         f"simulations (sd {self.final['std']:.3g})")
        lines.append(f"# seed {cfg.seed}, {self.generation + 1} of {cfg.generations} generations, "
                     f"{cfg.lineages} lineage(s)")
        if cfg.command:
            lines.append(f"# command: {cfg.command}")
        return lines

    def best_text(self) -> str:
        from ..format import format_tree

        best = self.best()
        what = "fittest individual" if self.done else "fittest individual so far"
        return "\n".join(self._header(best, what)) + "\n" + format_tree(parse_tree(best.tree))

    def simplified_text(self) -> str:
        from ..format import format_tree
        from ..simplify import simplify

        best = self.best()
        simple = simplify(parse_tree(best.tree))
        what = "fittest individual" if self.done else "fittest individual so far"
        head = self._header(best, f"{what}, simplified by kbt simplify")
        return "\n".join(head) + "\n" + format_tree(simple)

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> dict:
        return {
            "format": FORMAT, "version": VERSION,
            "config": self.config.to_dict(),
            "generation": self.generation,
            "elapsed": self.elapsed,
            "evaluations": self.evaluations,
            "lineages": [{
                "index": lin.index,
                "rng": _rng_to_json(lin.rng),
                "population": [{"tree": text_of(ind), "fitness": ind.fitness.values[0], "born": ind.born}
                               for ind in lin.population],
                "history": lin.history,
            } for lin in self.lineages],
            "hall_of_fame": [b.as_dict() for b in self.hall_of_fame],
            "final": self.final,
        }

    @classmethod
    def resume(cls, out_dir: str | Path, evaluator: Evaluator, progress: Progress | None = None,
               should_stop: Callable[[], int] | None = None) -> Evolution:
        path = Path(out_dir) / CHECKPOINT
        data = load_checkpoint(path)
        try:
            config = EvolveConfig.from_dict(data["config"])
            ev = cls(config, out_dir, evaluator, progress, should_stop)
            ev.generation = int(data["generation"])
            ev.elapsed = float(data["elapsed"])
            ev.evaluations = int(data["evaluations"])
            ev.lineages = [Lineage(int(d["index"]), _rng_from_json(d["rng"]),
                                   [_individual(p, path) for p in d["population"]],
                                   list(d["history"])) for d in data["lineages"]]
            ev.hall_of_fame = [Best(**b) for b in data["hall_of_fame"]]
            ev.final = data["final"]
        except (KeyError, TypeError, ValueError) as err:
            raise UsageError(f"{path}: not a valid kbt evolve checkpoint "
                             f"({type(err).__name__}: {err})") from None
        if len(ev.lineages) != (config.lineages if ev.generation >= 0 else 0) or not (
                -1 <= ev.generation < config.generations):
            raise UsageError(f"{path}: checkpoint does not match its own configuration")
        return ev


def load_checkpoint(path: Path) -> dict:
    text = read_file(path, missing=f"{path.parent}: no {CHECKPOINT} here, nothing to resume")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise UsageError(f"{path}:{err.lineno}:{err.colno}: not valid JSON: {err.msg}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UsageError(f"{path}: not a kbt evolve checkpoint")
    if data.get("version") != VERSION:
        raise UsageError(f"{path}: checkpoint version {data.get('version')}, this kbt reads {VERSION}")
    return data


def _individual(entry: dict, source: Path) -> Individual:
    ind = Individual(from_node(parse_tree(entry["tree"], str(source))))
    ind.fitness.values = (float(entry["fitness"]),)
    ind.born = int(entry["born"])
    return ind


def _rng_to_json(state: tuple) -> list:
    version, internal, gauss = state
    return [version, list(internal), gauss]


def _rng_from_json(data: list) -> tuple:
    version, internal, gauss = data
    return (int(version), tuple(int(x) for x in internal), gauss)

"""kbt evolve: the paper's genetic programming, parallel, resumable, on a Dask cluster if asked."""

from __future__ import annotations

import json
import shlex
import signal
import time
from pathlib import Path

import click

from kbt.errors import UsageError

from .common import FiniteFloat, json_option, print_json, stderr_console, warn_not_simulated

EXIT_SIGINT, EXIT_SIGTERM = 130, 143

# Options that define a run; the checkpoint fixes them, so --resume refuses them.
RUN_OPTIONS = ("output", "generations", "population", "seed", "lineages", "final_runs", "world", "sims",
               "test_length", "strategy", "migration_interval", "migrants", "savings", "max_simulations",
               "elite", "tournament", "crossover", "mut_subtree", "mut_shrink", "mut_node", "mut_ephemeral",
               "max_depth", "init_min_depth", "init_max_depth", "subtree_min_depth", "subtree_max_depth",
               "hof_size")

_HELP = f"""Evolve behaviour trees for the foraging task (the paper's strongly typed GP).

\b
Defaults are the paper's Table 3. Writes RUN_DIR/:
  best.bt             fittest tree, header: fitness, generation, seed, command
  best.simplified.bt  the same after kbt simplify
  history.csv         per lineage and generation: max/mean/median/min fitness,
                      tree sizes, evaluations, wall time
  hall_of_fame.json   the best distinct trees seen
  final.json          the final re-evaluation of every lineage's best (per-run
                      fitness); `kbt report RUN_DIR` tabulates it (Table 4)
  checkpoint.json     everything needed to continue (written every generation)

\b
Strategies (--strategy): paper (Table 3, the default); noise (the elite are
re-evaluated on every generation's fresh seed and keep the mean of all their
evaluations); islands (every --migration-interval generations the --migrants
best of each lineage replace the worst of the next, in a ring).
--max-simulations caps the simulations of the evolution (for comparisons at
an equal budget): no generation starts that could exceed it.

\b
Ctrl-C or SIGTERM stops at once, keeps the last complete checkpoint and exits
{EXIT_SIGINT} (SIGINT) or {EXIT_SIGTERM} (SIGTERM); `kbt evolve --resume RUN_DIR` then
finishes exactly as an uninterrupted run would. A second Ctrl-C aborts.
Results are identical for any --workers and on any Dask cluster.
"""


class _Stop:
    """First SIGINT/SIGTERM: ask the loop to stop (it polls). Second: abort now.

    Once the run is complete (`finished()`), a signal only notes itself: the
    outputs are whole, the summary is still printed and the exit code is 0.
    The handlers stay installed to the end of the process, so no signal meets
    the default action (death without a summary) in the last moments.
    """

    def __init__(self):
        self.code = 0
        self.late = 0
        self.done = False

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.done:
            self.late = signum
            return
        if self.code:
            raise KeyboardInterrupt
        self.code = EXIT_SIGINT if signum == signal.SIGINT else EXIT_SIGTERM

    def finished(self) -> None:
        self.done = True

    def __call__(self) -> int:
        return 0 if self.done else self.code

    def __exit__(self, *exc):
        # Keep handling signals until the process ends: a finished run only
        # notes them; an unfinished one is already on its way out.
        self.done = True


class _Bar:
    """The rich progress bar on stderr (kbt.evolve.run.Progress)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None
        self.evals = 0
        self.t0 = time.perf_counter()
        self.gen_done = 0

    def begin(self, generations: int, done: int, lineages: int) -> None:
        if self.quiet:
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("gen {task.fields[gen]}"), BarColumn(), TextColumn("{task.fields[info]}"),
            TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), console=stderr_console())
        self.bar.start()
        self.gen_done = done
        self.task = self.bar.add_task("evolve", total=generations, completed=done,
                                      gen=f"{done}/{generations}", info="", rate="")
        self.total = generations

    def evaluated(self, done: int, total: int) -> None:
        if self.bar:
            self.bar.update(self.task, completed=self.gen_done + done / max(total, 1), rate=self._rate(done))

    def _rate(self, pending: int = 0) -> str:
        dt = time.perf_counter() - self.t0
        return f"{(self.evals + pending) / dt:.1f} evals/s" if dt > 0 else ""

    def generation(self, generation: int, best: float, mean: float, evaluations: int) -> None:
        self.evals += evaluations
        self.gen_done = generation + 1
        if self.bar:
            self.bar.update(self.task, completed=self.gen_done, gen=f"{self.gen_done}/{self.total}",
                            info=f"best {best:.4f} mean {mean:.4f}", rate=self._rate())

    def final(self, done: int, total: int) -> None:
        if self.bar:
            self.bar.update(self.task, gen="final", info=f"re-evaluating a lineage best: {done}/{total} batches")

    def close(self) -> None:
        if self.bar:
            self.bar.stop()


def _opt(name: str, type_, default, help_: str):
    return click.option(name, type=type_, default=default, show_default=True, help=help_)


_prob = FiniteFloat(0.0, 1.0)


@click.command(help=_HELP)
@click.option("-o", "--output", "output", type=click.Path(file_okay=False), default=None,
              help="Run directory.  [default: runs/seed<SEED>]")
@_opt("--generations", click.IntRange(min=1), 200, "Generations, counting the initial population.")
@_opt("--population", click.IntRange(min=2), 25, "Population of each lineage.")
@_opt("--seed", click.IntRange(min=0), 0, "Run seed: everything random derives from it.")
@_opt("--workers", click.IntRange(min=1), 1, "Local worker processes for the simulations.")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Evaluate on a Dask cluster: the scheduler's address, e.g. tcp://10.0.0.5:8786.")
@click.option("--scheduler-timeout", type=FiniteFloat(min=0, min_open=True), default=20.0,
              show_default=True, metavar="SECONDS",
              help="How long to wait for the Dask scheduler and its first worker.")
@_opt("--lineages", click.IntRange(min=1), 1, "Independent lineages (the paper ran 25).")
@_opt("--final-runs", click.IntRange(min=0), 200,
      "Simulations re-evaluating the overall best at the end (0: skip).")
@click.option("--resume", "resume", type=click.Path(file_okay=False), default=None, metavar="RUN_DIR",
              help="Continue the run in RUN_DIR from its checkpoint (its settings are kept).")
@click.option("--world", multiple=True, metavar="FILE.toml|PRESET",
              help="World parameters, as for kbt sim: a TOML file or a preset (kilobox), repeatable, later "
                   "ones overriding earlier ones (default: the paper's world).")
@click.option("--sims", type=click.IntRange(min=1), default=None,
              help="Simulations per fitness evaluation.  [default: the world's `runs`, 10]")
@click.option("--test-length", type=FiniteFloat(min=0, min_open=True), default=None, metavar="SECONDS",
              help="Simulated seconds per simulation.  [default: the world's `test_length`, 300]")
@_opt("--elite", click.IntRange(min=0), 3, "Elite copied unchanged (and not re-evaluated).")
@_opt("--tournament", click.IntRange(min=1), 3, "Tournament size.")
@_opt("--crossover", _prob, 0.8, "One-point crossover probability, per pair of non-elite.")
@_opt("--mut-subtree", _prob, 0.05, "Probability of replacing a subtree by a random one.")
@_opt("--mut-shrink", _prob, 0.1, "Probability of replacing a branch by one of its children.")
@_opt("--mut-node", _prob, 0.5, "Probability of replacing a node by one with the same argument types.")
@_opt("--mut-ephemeral", _prob, 0.5, "Probability of changing one constant.")
@click.option("--max-depth", type=click.IntRange(min=1), default=None,
              help="Deepest tree allowed (levels; a leaf is 1).  [default: the kilobot's stack budget, 31]")
@_opt("--init-min-depth", click.IntRange(min=1), 2, "Initial trees: fewest levels.")
@_opt("--init-max-depth", click.IntRange(min=1), 5, "Initial trees: most levels.")
@_opt("--subtree-min-depth", click.IntRange(min=1), 1, "Subtree mutation: fewest levels of the new subtree.")
@_opt("--subtree-max-depth", click.IntRange(min=1), 3, "Subtree mutation: most levels of the new subtree.")
@_opt("--hof-size", click.IntRange(min=1), 10, "Trees kept in the hall of fame.")
@click.option("--strategy", type=click.Choice(["paper", "noise", "islands"]), default="paper", show_default=True,
              help="Search strategy (see above).")
@_opt("--migration-interval", click.IntRange(min=1), 5, "islands: generations between migrations.")
@_opt("--migrants", click.IntRange(min=1), 1, "islands: individuals each lineage sends to the next.")
@click.option("--savings/--no-savings", default=True, show_default=True,
              help="Exact savings: trees that never move get fitness 0 unsimulated, trees whose simplified "
                   "forms agree share one simulation (same results, fewer simulations).")
@_opt("--max-simulations", click.IntRange(min=0), 0,
      "Budget of simulations for the evolution (0: none); the run ends before a generation that could "
      "exceed it.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or messages on stderr.")
@json_option
@click.pass_context
def evolve(ctx: click.Context, **opts) -> None:
    from kbt.evolve import Evolution, EvolveConfig, Variation, make_evaluator
    from kbt.evolve.lock import RunLock
    from kbt.evolve.run import CHECKPOINT, header_safe
    from kbt.evolve.schema import load_checkpoint
    from kbt.resources import Budget
    from kbt.sim import World

    quiet, as_json = opts.pop("quiet"), opts.pop("as_json")
    workers, scheduler, resume = opts.pop("workers"), opts.pop("scheduler"), opts.pop("resume")
    scheduler_timeout = opts.pop("scheduler_timeout")
    if scheduler and workers > 1:
        raise UsageError("--workers and --scheduler: choose one (a Dask cluster has its own workers)")
    given = [name for name in RUN_OPTIONS
             if ctx.get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE]
    if resume:
        if given:
            flags = ", ".join("--" + n.replace("_", "-") if n != "output" else "-o" for n in given)
            raise UsageError(f"--resume keeps the run's own settings; drop {flags}")
        out = Path(resume)
    else:
        if opts["strategy"] != "islands":
            extra = [n for n in ("migration_interval", "migrants") if n in given]
            if extra:
                raise UsageError(f"--{extra[0].replace('_', '-')} is an option of --strategy islands, "
                                 f"not of --strategy {opts['strategy']}")
        out = Path(opts["output"] or f"runs/seed{opts['seed']}")
        world = World.resolve(opts["world"])
        warn_not_simulated(world)
        world_dict = world.to_dict()
        overrides = {k: v for k, v in (("runs", opts["sims"]), ("test_length", opts["test_length"]))
                     if v is not None}
        if overrides:
            world_dict = World.from_dict({**world_dict, **overrides}, "--sims/--test-length").to_dict()
        variation = Variation(
            elite=opts["elite"], tournament=opts["tournament"], crossover=opts["crossover"],
            mut_subtree=opts["mut_subtree"], mut_shrink=opts["mut_shrink"], mut_node=opts["mut_node"],
            mut_ephemeral=opts["mut_ephemeral"],
            max_depth=opts["max_depth"] or Budget().max_depth(),
            init_min_depth=opts["init_min_depth"], init_max_depth=opts["init_max_depth"],
            subtree_min_depth=opts["subtree_min_depth"], subtree_max_depth=opts["subtree_max_depth"])
        config = EvolveConfig(
            generations=opts["generations"], population=opts["population"], lineages=opts["lineages"],
            final_runs=opts["final_runs"], seed=opts["seed"], hof_size=opts["hof_size"],
            variation=variation, world=world_dict, command=_command_line(ctx),
            strategy=opts["strategy"], migration_interval=opts["migration_interval"],
            migrants=opts["migrants"], savings=opts["savings"], max_simulations=opts["max_simulations"])
        config.check()

    bar = _Bar(quiet)
    with _Stop() as stop, RunLock(out):
        # Under the lock: nobody else can create, continue or change this run now.
        if resume:
            config = EvolveConfig.from_dict(load_checkpoint(out / CHECKPOINT)["config"])
        elif (out / CHECKPOINT).exists():
            raise UsageError(f"{out} already holds a run: continue it with --resume {out}, "
                             "or choose another -o")
        if not scheduler:
            workers = _cap_workers(workers, config, quiet)
        world_json = json.dumps(config.world, sort_keys=True)
        with make_evaluator(world_json, workers, scheduler, scheduler_timeout) as evaluator:
            if resume:
                run = Evolution.resume(out, evaluator, bar, stop)
            else:
                run = Evolution(config, out, evaluator, bar, stop)
            if not quiet:
                cfg = run.config
                what = ("resuming at generation " + str(run.generation + 1)) if resume else "starting"
                click.echo(f"kbt evolve: {what}: {cfg.lineages} lineage(s) x {cfg.generations} generations x "
                           f"{cfg.population} trees, {cfg.sims} simulations each, strategy {cfg.strategy}, "
                           f"on {evaluator.description} -> {header_safe(str(out))}", err=True)
            try:
                summary = run.run()
            finally:
                bar.close()
            stop.finished()
        if as_json:
            print_json(summary)
        else:
            best = summary["best"]
            click.echo(f"best fitness {best['fitness']:.6g} (lineage {best['lineage']}, "
                       f"generation {best['generation']}): {header_safe(str(out / 'best.bt'))}")
            if "final" in summary:
                f = summary["final"]
                n = len(summary.get("final_lineages", [])) or 1
                click.echo(f"re-evaluated over {f['runs']} simulations: {f['mean']:.6g} (sd {f['std']:.3g}); "
                           f"{n} lineage best(s) re-evaluated, see: kbt report {header_safe(str(out))}")
        if stop.late:
            click.echo("kbt evolve: a signal arrived after the run was complete; its outputs are whole",
                       err=True)


def _cap_workers(workers: int, config, quiet: bool) -> int:
    """At most one worker a task of the largest step; a warning above the cores this process may use."""
    import math
    import os

    batch = int(config.world.get("batch", 10))
    most = max(config.lineages * config.population,
               config.lineages * math.ceil(config.final_runs / max(batch, 1)), 1)
    if workers > most:
        if not quiet:
            click.echo(f"kbt evolve: --workers {workers} capped at {most}: no step of this run has more "
                       "tasks", err=True)
        workers = most
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    if workers > cores and not quiet:
        click.echo(f"kbt evolve: warning: --workers {workers} is more than the {cores} core(s) here; "
                   "the workers will share them", err=True)
    return workers


def _command_line(ctx: click.Context) -> str:
    """The command that reproduces this run: the options given that shape it, spelled canonically.

    --workers, --scheduler, --quiet and --json change where and how it runs,
    not what it computes, so they are left out (the outputs stay identical).
    """
    words = ["kbt", "evolve"]
    for param in ctx.command.params:
        if (param.name not in RUN_OPTIONS
                or ctx.get_parameter_source(param.name) != click.core.ParameterSource.COMMANDLINE):
            continue
        value = ctx.params[param.name]
        if getattr(param, "is_flag", False) and param.secondary_opts:
            words.append(param.opts[0] if value else param.secondary_opts[0])
            continue
        flag = max(param.opts, key=len)
        words += [flag, str(value)]
    return shlex.join(words)

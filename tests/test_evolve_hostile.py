"""kbt evolve under hostile input (issue 13's evolve rows), each row as a class.

C4/W5 the checkpoint's one schema: every corruption is one UsageError line
      (a table of corruptions, then random type/value mutations of every leaf);
U3    an invalid tree names lineage and individual (test_evolve_loop.py);
L1    the run directory is locked for the run's whole life, resume included;
C8    initial trees respect the tree budget; bounds that cannot are one line;
W4    header values are escaped, so best.bt always parses;
C5    a malformed or unreachable --scheduler is refused at once;
U4    --workers is capped at the tasks a step has, with a warning above the cores;
U7    a signal after the run is complete changes nothing.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import signal
import subprocess
import sys
import time

import pytest
from test_evolve_cli import ENV, SMALL_WORLD, kbt
from test_evolve_loop import CFG, Counting

from kbt.errors import KbtError, UsageError
from kbt.evolve.convert import text_of
from kbt.evolve.evaluate import Evaluator
from kbt.evolve.operators import Variation
from kbt.evolve.pset import MAX_NODES, TreeBudgetError, bt_size, generate, primitive_set
from kbt.evolve.run import BEST, CHECKPOINT, Evolution, EvolveConfig, header_safe
from kbt.evolve.schema import load_checkpoint
from kbt.parse import parse_tree


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "small.toml"
    path.write_text(SMALL_WORLD)
    return path


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("base")
    cfg = EvolveConfig(**{**CFG.__dict__, "generations": 3, "final_runs": 4, "strategy": "noise"})
    Evolution(cfg, d / "run", Evaluator("{}", Counting())).run()
    return json.loads((d / "run" / CHECKPOINT).read_text())


def P(c):
    return c["lineages"][0]["population"][0]


CORRUPTIONS = {
    "tree_not_string": lambda c: P(c).update(tree=5),
    "population_empty": lambda c: c["lineages"][0].update(population=[]),
    "lineages_float": lambda c: c["config"].update(lineages=2.0),
    "lineages_bool": lambda c: c["config"].update(lineages=True),
    "final_runs_float": lambda c: c["config"].update(final_runs=2.5),
    "seed_float": lambda c: c["config"].update(seed=3.5),
    "seed_negative": lambda c: c["config"].update(seed=-1),
    "hof_size_float": lambda c: c["config"].update(hof_size=2.5),
    "elite_float": lambda c: c["config"]["variation"].update(elite=2.5),
    "tournament_float": lambda c: c["config"]["variation"].update(tournament=2.5),
    "crossover_string": lambda c: c["config"]["variation"].update(crossover="0.8"),
    "variation_unknown": lambda c: c["config"]["variation"].update(bogus=1),
    "strategy_unknown": lambda c: c["config"].update(strategy="annealing"),
    "savings_int": lambda c: c["config"].update(savings=1),
    "rng_short": lambda c: c["lineages"][0].update(rng=[3, [1, 2, 3], None]),
    "rng_version": lambda c: c["lineages"][0]["rng"].__setitem__(0, 99),
    "rng_position": lambda c: c["lineages"][0]["rng"][1].__setitem__(624, 10**6),
    "rng_word": lambda c: c["lineages"][0]["rng"][1].__setitem__(3, -4),
    "history_ints": lambda c: c["lineages"][0].update(history=[1, 2]),
    "history_extra_key": lambda c: c["lineages"][0]["history"][0].update(bogus=1),
    "history_gen_str": lambda c: c["lineages"][0]["history"][0].update(generation="x"),
    "history_missing": lambda c: c["lineages"][0]["history"].pop(),
    "hof_fitness_str": lambda c: c["hall_of_fame"][0].update(fitness="abc"),
    "hof_too_long": lambda c: c.update(hall_of_fame=c["hall_of_fame"] * 20),
    "final_int": lambda c: c.update(final=5),
    "final_empty": lambda c: c.update(final={}),
    "final_partial": lambda c: c.update(final={"tree": "mf()"}),
    "final_runs_mismatch": lambda c: c["final"]["lineages"][0].update(runs=99),
    "final_lineage_twice": lambda c: c["final"]["lineages"].__setitem__(1, c["final"]["lineages"][0]),
    "world_not_dict": lambda c: c["config"].update(world=[1]),
    "world_unknown_key": lambda c: c["config"]["world"].update(bogus=1),
    "generation_too_big": lambda c: c.update(generation=99),
    "born_in_future": lambda c: P(c).update(born=50),
    "evals_missing": lambda c: P(c).pop("evals"),
    "evals_nan_literal": lambda c: P(c).update(evals=["NaN"]),
    "index_wrong": lambda c: c["lineages"][1].update(index=0),
    "lineage_missing_key": lambda c: c["lineages"][0].pop("rng"),
    "config_unknown": lambda c: c["config"].update(bogus=1),
    "config_check": lambda c: c["config"]["variation"].update(elite=50),
}


def _write(tmp_path, data, raw: str | None = None):
    d = tmp_path / "ck"
    d.mkdir(exist_ok=True)
    (d / CHECKPOINT).write_text(raw if raw is not None else json.dumps(data))
    return d


def _refused(d) -> str:
    with pytest.raises(UsageError) as info:
        Evolution.resume(d, Evaluator("{}", Counting()))
    text = str(info.value)
    assert "\n" not in text and str(d / CHECKPOINT) in text
    return text


def test_the_base_checkpoint_resumes(base, tmp_path):
    Evolution.resume(_write(tmp_path, base), Evaluator("{}", Counting()))


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_each_corruption_is_one_line(base, tmp_path, name):
    c = copy.deepcopy(base)
    CORRUPTIONS[name](c)
    _refused(_write(tmp_path, c))


@pytest.mark.parametrize("raw, message", [
    ('{"format": "kbt-evolve-checkpoint", "version": 1, "x": ' + "[" * 100000 + "]" * 100000 + "}",
     "nested too deeply"),
    (None, "NaN is not a JSON number"),
    (None, "finite"),  # 1e400
    (None, "Infinity is not a JSON number"),
], ids=["deep", "nan", "1e400", "infinity"])
def test_deep_json_and_non_finite_numbers(base, tmp_path, raw, message):
    if raw is None:
        text = json.dumps(base)
        value = {"NaN is not a JSON number": "NaN", "finite": "1e400",
                 "Infinity is not a JSON number": "-Infinity"}[message]
        old = json.dumps(P(base)["fitness"])
        raw = text.replace(f'"fitness": {old}', f'"fitness": {value}', 1)
        assert raw != text
    assert message in _refused(_write(tmp_path, None, raw))


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list) and obj:
        for i, v in enumerate(obj):
            yield from _leaves(v, path + (i,))
    else:
        yield path


HOSTILE_VALUES = [None, True, -1, 0, 2.5, 1e300, -1e300, "x", "", [], {}, [1], {"a": 1}, 10**30]


def test_random_mutations_load_or_are_one_line_errors(base, tmp_path):
    """Every leaf of the checkpoint, replaced by hostile values: never anything but a UsageError."""
    rng = random.Random(7)
    paths = list(_leaves(base))
    # The rng state has 625 words: sample those, take every other leaf.
    paths = [p for p in paths if not (len(p) > 3 and p[2] == "rng")] + \
        [p for p in paths if len(p) > 3 and p[2] == "rng"][:5]
    paths = rng.sample(paths, min(len(paths), 60))
    loaded = refused = 0
    for path in paths:
        for value in rng.sample(HOSTILE_VALUES, 3):
            c = copy.deepcopy(base)
            node = c
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
            d = _write(tmp_path, c)
            try:
                ev = Evolution.resume(d, Evaluator("{}", Counting()))
            except UsageError as err:
                assert "\n" not in str(err)
                refused += 1
                continue
            # What loads must run: resuming it cannot crash on a type.
            try:
                ev.run()
            except KbtError:
                pass
            loaded += 1
    assert refused > loaded > 0


def test_resume_of_a_corrupt_checkpoint_on_the_command_line(base, tmp_path):
    c = copy.deepcopy(base)
    P(c).update(fitness=1e400)
    d = _write(tmp_path, None, json.dumps(c).replace("Infinity", "1e400"))
    proc = kbt("evolve", "--resume", str(d), check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "population[0].fitness" in proc.stderr


def test_a_simulator_returning_nan_is_an_error_and_nothing_is_saved(tmp_path):
    def nan(text, world_json, seed, start, stop):
        return [math.nan] * (stop - start)

    ev = Evolution(CFG, tmp_path / "n", Evaluator("{}", nan))
    with pytest.raises(KbtError, match="returned fitness nan"):
        ev.run()
    data = load_checkpoint(tmp_path / "n" / CHECKPOINT)
    assert data["generation"] == -1


# ---------------------------------------------------------------------- L1


def _popen(*args):
    return subprocess.Popen([sys.executable, "-m", "kbt", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def test_the_run_directory_is_locked_for_the_runs_whole_life(world, tmp_path):
    run = tmp_path / "run"
    args = ["evolve", "-o", str(run), "--world", str(world), "--generations", "40", "--population", "10",
            "--final-runs", "0", "--seed", "1", "-q"]
    first = _popen(*args)
    try:
        deadline = time.monotonic() + 60
        while not (run / CHECKPOINT).exists():
            assert time.monotonic() < deadline and first.poll() is None
            time.sleep(0.05)
        for second in (args, ["evolve", "--resume", str(run), "-q"], ["report", "--reevaluate", str(run)]):
            proc = kbt(*second, check=False)
            assert proc.returncode == 2 and "Traceback" not in proc.stderr
            assert f"in use by kbt evolve (pid {first.pid} on " in proc.stderr
            assert len(proc.stderr.strip().splitlines()) == 1
        first.send_signal(signal.SIGKILL)
        first.communicate(timeout=60)
        # The kernel released the lock with its holder: the next command gets past it.
        proc = kbt("report", "--reevaluate", str(run), check=False)
        assert proc.returncode == 2 and "the run is not finished" in proc.stderr
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()


def test_two_runs_started_together_one_wins(world, tmp_path):
    run = tmp_path / "race"
    args = ["evolve", "-o", str(run), "--world", str(world), "--generations", "2", "--population", "4",
            "--final-runs", "0", "-q"]
    procs = [_popen(*args) for _ in range(2)]
    codes = []
    for p in procs:
        _, err = p.communicate(timeout=120)
        codes.append((p.returncode, err))
    assert sorted(c for c, _ in codes) == [0, 2]
    loser = next(err for c, err in codes if c == 2)
    assert "in use by kbt evolve" in loser or "already holds a run" in loser


# ---------------------------------------------------------------------- C8


def test_generated_trees_never_pass_the_node_budget():
    random.seed(3)
    pset = primitive_set()
    for lo, hi in ((2, 5), (3, 7), (1, 9)):
        for _ in range(40):
            try:
                assert bt_size(generate(pset, lo, hi, full=random.random() < 0.5)) <= MAX_NODES
            except TreeBudgetError:
                pass
    with pytest.raises(TreeBudgetError, match="lower the minimum depth"):
        generate(pset, 20, 20, full=True)


def test_paper_depths_draw_exactly_as_the_unbounded_generator():
    from kbt.evolve.pset import _generate

    for seed in range(30):
        for full in (False, True):
            random.seed(seed)
            a = text_of(generate(primitive_set(), 2, 5, full=full))
            state = random.getstate()
            random.seed(seed)
            b = text_of(_generate(primitive_set(), 2, 5, None, full))
            assert a == b and random.getstate() == state


@pytest.mark.parametrize("change, message", [
    ({"init_min_depth": 20, "init_max_depth": 20}, "--init-min-depth/--init-max-depth 20..20"),
    ({"init_min_depth": 31, "init_max_depth": 31}, "do not fit the kilobot's tree memory"),
    ({"subtree_min_depth": 25, "subtree_max_depth": 25}, "--subtree-min-depth/--subtree-max-depth 25..25"),
])
def test_depth_bounds_beyond_the_budget_are_refused_up_front(tmp_path, change, message):
    v = Variation(**change)
    with pytest.raises(UsageError, match=message):
        Evolution(EvolveConfig(**{**CFG.__dict__, "variation": v}), tmp_path, Evaluator("{}", Counting()))


def test_deep_init_on_the_command_line_is_one_line_and_quick(tmp_path):
    proc = kbt("evolve", "-o", str(tmp_path / "d"), "--init-min-depth", "20", "--init-max-depth", "20",
               check=False, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "tree memory" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_sigterm_during_initialisation_stops_the_run(world, tmp_path):
    # Many lineages of deep trees: initialisation takes seconds, and polls for signals per lineage.
    run = tmp_path / "init"
    p = _popen("evolve", "-o", str(run), "--world", str(world), "--lineages", "3000", "--population", "25",
               "--init-min-depth", "5", "--init-max-depth", "5", "-q")
    deadline = time.monotonic() + 60
    while not (run / CHECKPOINT).exists():
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.02)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and "before the first generation was complete" in err


# ---------------------------------------------------------------------- W4


@pytest.mark.parametrize("hostile", ["nl\nx", "cr\rx", "ff\x0cx", "ls\u2028x", "nel\x85x", "tab\tx", "vt\x0bx"])
def test_header_values_are_escaped_so_best_bt_parses(tmp_path, hostile):
    cfg = EvolveConfig(**{**CFG.__dict__, "generations": 2, "final_runs": 0, "command": f"kbt evolve -o {hostile}"})
    Evolution(cfg, tmp_path / "h", Evaluator("{}", Counting())).run()
    for name in (BEST, "best.simplified.bt"):
        text = (tmp_path / "h" / name).read_text()
        parse_tree(text)
        header = [line for line in text.splitlines() if line.startswith("#")]
        assert any(header_safe(f"kbt evolve -o {hostile}") in line for line in header)
        assert all(line.startswith("# ") for line in text.split("\n")[: len(header)])


def test_output_directory_with_a_newline_on_the_command_line(world, tmp_path):
    out = tmp_path / "nl\nx"
    kbt("evolve", "-o", str(out), "--world", str(world), "--generations", "2", "--population", "4",
        "--final-runs", "0", "-q")
    parse_tree((out / BEST).read_text())
    assert "nl\\nx" in (out / BEST).read_text()


# ---------------------------------------------------------------------- C5, U4


@pytest.mark.parametrize("address, message", [
    ("notanaddress", "not a Dask address"),
    ("tcp://", "not a Dask address"),
    ("tcp://127.0.0.1:99999", "not a Dask address"),
    ("tcp://no-such-host.invalid:8786", "unknown host"),
    ("tcp://127.0.0.1:1", "cannot connect to a Dask scheduler"),
])
def test_bad_scheduler_addresses_are_refused_at_once(tmp_path, address, message):
    proc = kbt("evolve", "-o", str(tmp_path / "s"), "--scheduler", address, "-q", check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_workers_are_capped_at_the_tasks_and_warned_above_the_cores(world, tmp_path):
    from kbt.cli.evolve import _cap_workers

    cfg = EvolveConfig(population=4, lineages=2, final_runs=30, world={"batch": 10})
    assert _cap_workers(1000, cfg, quiet=True) == 8
    assert _cap_workers(3, cfg, quiet=True) == 3
    cfg = EvolveConfig(population=2, lineages=1, final_runs=300, world={"batch": 10})
    assert _cap_workers(1000, cfg, quiet=True) == 30
    proc = kbt("evolve", "-o", str(tmp_path / "w"), "--world", str(world), "--generations", "1",
               "--population", "3", "--elite", "1", "--final-runs", "0", "--sims", "1", "--workers", "1000")
    assert "--workers 1000 capped at 3" in proc.stderr
    cores = len(os.sched_getaffinity(0))
    if cores < 3:
        assert f"more than the {cores} core(s)" in proc.stderr


# ---------------------------------------------------------------------- U7


def test_a_signal_after_the_run_is_complete_is_only_noted():
    from kbt.cli.evolve import _Stop

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with _Stop() as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            assert stop() == 143  # during the run: a request to stop
            stop.finished()
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)  # a second signal no longer aborts either
            time.sleep(0.01)
            assert stop() == 0 and stop.late == signal.SIGINT
        # After the command: still handled, never the default action (death, no summary).
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stop.late == signal.SIGTERM
    finally:
        for s, h in old.items():
            signal.signal(s, h)

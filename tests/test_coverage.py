"""kbt sim --coverage: counts per node from replayed ticks.

Counts are checked on recordings made with the reference interpreter
(`_recorded_run`: sensors chosen, one robot with padding rows, a planted
divergence) against per-tick traces, and on real runs of both engines, whose
every tick's motor the replay checks.
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from kbt.coverage import Coverage
from kbt.interp import run_trace
from kbt.nodes import count_nodes
from kbt.parse import parse_tree
from kbt.randtree import random_inputs, random_tree
from kbt.sim import World, simulate
from kbt.trace import NOT_TICKED, ReplayError, trace_inputs

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class _Traj:  # the fields coverage reads, as the engine records them
    time: np.ndarray
    x: np.ndarray
    motor: np.ndarray
    blackboard: np.ndarray
    draws: np.ndarray


@dataclass
class _Run:
    run: int
    trajectory: _Traj


def _recorded_run(tree, run: int, robots: int = 4, ticks: int = 30, short: int = 2):
    """A run recorded by the interpreter: robot k's sensors random; the last robot `short` ticks fewer (padding)."""
    rng = np.random.default_rng(run)
    bb = np.zeros((ticks, robots, 10), dtype=np.float32)
    draws = rng.random((ticks, robots, 6), dtype=np.float32)
    motor = np.zeros((ticks, robots), dtype=np.int8)
    time = np.tile(np.arange(ticks, dtype=float)[:, None] * 0.5 + 0.1, (1, robots))
    inputs = []
    for k in range(robots):
        n = ticks - (short if k == robots - 1 else 0)
        inp = random_inputs(rng, n)
        _, boards = run_trace(tree, inp, lambda t, key, k=k: float(draws[t, k, key]))
        bb[:n, k, 3:] = inp
        bb[1:n, k, 1:3] = boards[:-1, 1:3]
        motor[:n, k] = boards[:, 0]
        time[n:, k] = 0.0
        inputs.append((inp, k))
    return _Run(run, _Traj(time, time, motor, bb, draws)), inputs


def test_counts_match_per_tick_traces():
    rng = random.Random(5)
    for case in range(25):
        tree = random_tree(rng)
        cov = Coverage.empty(tree)
        want = np.zeros((count_nodes(tree), 3), dtype=np.int64)
        for run in range(3):
            res, inputs = _recorded_run(tree, run + 10 * case)
            cov.add_run(res)
            for inp, k in inputs:
                d = res.trajectory.draws
                for rec in trace_inputs(tree, inp, lambda t, key, k=k, d=d: float(d[t, k, key])):
                    for i, s in enumerate(rec.nodes):
                        if s != NOT_TICKED:
                            want[i, s] += 1
        np.testing.assert_array_equal(cov.counts, want)
        assert cov.ticks[0] == cov.robot_ticks == 3 * (4 * 30 - 2)
        js = cov.to_json()
        assert js["format"] == "kbt-coverage-1" and js["runs"] == 3 and js["robots"] == 4
        assert [n["never_ticked"] for n in js["nodes"]] == (cov.ticks == 0).tolist()


def test_never_ticked_nodes_are_marked_and_divergence_is_caught():
    tree = parse_tree("selm2(successl(), seqm2(mf(), ml()))")
    res, _ = _recorded_run(tree, 0)
    cov = Coverage.empty(tree)
    cov.add_run(res)
    assert cov.ticks.tolist() == [118, 118, 0, 0, 0]
    assert cov.notes()[2] is None and "118" in cov.notes()[0]
    res.trajectory.motor[3, 1] = 3
    with pytest.raises(ReplayError, match="run 0, robot 1: tick 3"):
        Coverage.empty(tree).add_run(res)


def test_show_status_draws_a_coverage(tmp_path):
    tree_path = ROOT / "trees" / "paper_fig5.bt"
    tree = parse_tree(tree_path.read_text())
    cov = Coverage.empty(tree)
    cov.add_run(_recorded_run(tree, 1)[0])
    f = tmp_path / "cov.json"  # as `kbt sim --coverage --json` writes it
    f.write_text(json.dumps({"tree": str(tree_path), "runs": 1, "coverage": cov.to_json()}, indent=2))
    r = subprocess.run([sys.executable, "-m", "kbt", "show", str(tree_path), "--status", str(f)],
                       capture_output=True, timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    out = r.stdout.decode()
    assert "coverage: 1 runs x 4 robots" in out and "ticks" in out
    assert out.count("never ticked") == int((cov.ticks == 0).sum())


@pytest.mark.parametrize("physics", ["kbt", "pymunk"])
def test_coverage_of_real_runs_replays_the_simulator_exactly(physics):
    world = World(physics=physics, test_length=20.0)
    for path in sorted((ROOT / "trees").glob("*.bt")) + sorted((ROOT / "tests" / "fixtures" / "interop").glob("*.bt")):
        tree = parse_tree(path.read_text())
        results = simulate(tree, world, 0, [0, 1], record=True)
        cov = Coverage.empty(tree)
        for res in results:
            cov.add_run(res)  # raises ReplayError if a motor differs from the simulation's
        assert cov.ticks[0] == cov.robot_ticks == 2 * world.n_robots * 40
        assert cov.runs == 2 and cov.robots == world.n_robots


def test_cli_sim_coverage_and_trace_run(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text("test_length = 20.0\n")
    tree = str(ROOT / "trees" / "random_walk.bt")
    r = subprocess.run([sys.executable, "-m", "kbt", "sim", tree, "--runs", "2", "--world", str(world),
                        "--coverage", "--json"], capture_output=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    cov = json.loads(r.stdout)["coverage"]
    assert cov["runs"] == 2 and cov["nodes"][0]["ticks"] == cov["robot_ticks"]
    (tmp_path / "cov.json").write_bytes(r.stdout)
    r = subprocess.run([sys.executable, "-m", "kbt", "show", tree, "--status", str(tmp_path / "cov.json")],
                       capture_output=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert "coverage: 2 runs x 25 robots" in r.stdout.decode()
    r = subprocess.run([sys.executable, "-m", "kbt", "trace", tree, "--run", "1", "--robot", "3", "--world",
                        str(world), "--json"], capture_output=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) > 10


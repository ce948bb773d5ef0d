"""kbt trace: per-node statuses against the reference interpreter, CSV inputs, JSON lines,
Groot2 logs against BehaviorTree.CPP's own FileLogger, and kbt show --status."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbt.errors import TreeError
from kbt.interp import Interpreter, run_trace
from kbt.nodes import Status
from kbt.parse import parse_tree
from kbt.randtree import random_inputs, random_tree
from kbt.trace import (
    NOT_TICKED,
    ReplayError,
    btlog_bytes,
    jsonl_lines,
    read_btlog,
    read_inputs_csv,
    replay,
    seeded_draw,
    trace_inputs,
)

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"


def kbt(*args: str, data: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kbt", *args], input=data, capture_output=True, timeout=120,
                          check=False)


def test_trace_agrees_with_the_interpreter_on_random_trees():
    rng = random.Random(7)
    for case in range(150):
        tree = random_tree(rng, max_depth=6)
        inputs = random_inputs(np.random.default_rng(case), 25)
        draw = seeded_draw(case)
        want_status, want_boards = run_trace(tree, inputs, draw)
        recs = list(trace_inputs(tree, inputs, draw))
        assert [r.status for r in recs] == want_status.tolist()
        np.testing.assert_array_equal(np.array([r.after for r in recs], dtype=np.float32), want_boards)
        kids = Interpreter(tree)._kids
        for r in recs:
            assert r.nodes[0] == r.status  # the root is ticked every tick
            for i, s in enumerate(r.nodes):
                if s != NOT_TICKED:  # a ticked node's parent was ticked, and a ticked
                    for c in kids[i]:  # child's RUNNING makes its parent RUNNING
                        if r.nodes[c] == Status.RUNNING:
                            assert s == Status.RUNNING
                else:
                    assert all(r.nodes[c] == NOT_TICKED for c in kids[i])


def test_trace_of_the_paper_tree_golden():
    tree = parse_tree(FIG5.read_text())
    inputs, _ = read_inputs_csv("detected_food,delta_dist_food\n1,0.5\n0,-0.1\n", "in.csv")
    r0, r1 = trace_inputs(tree, inputs, seeded_draw(0))
    S, F, R, N = Status.SUCCESS, Status.FAILURE, Status.RUNNING, NOT_TICKED
    # tick 0: send_signal (0) >= detected_food (1) fails; ml moves; 0.5 >= scratchpad; mf finds motors set
    assert r0.nodes[:8] == (R, F, F, N, R, R, S, S) and r0.nodes[8] == R and r0.motors == 1
    # tick 1: the inner seqm3 resumes at mf; then delta_dist_food -0.1 >= 0 fails; the last seqm3 starts ml
    assert r1.nodes[5:9] == (S, N, N, S) and r1.nodes[9] == F and r1.motors == 3


def test_csv_columns_in_any_order_missing_entries_are_zero_and_ticks_label():
    inputs, labels = read_inputs_csv("density , tick,detected_food\n0.5,10,1\n\n-1,11,0\n", "x.csv")
    assert labels == [10, 11]
    assert inputs.shape == (2, 7)
    assert inputs[0].tolist() == [0, 1, 0, 0.5, 0, 0, 0] and inputs[1, 3] == -1


@pytest.mark.parametrize("text,line,col,words", [
    ("detected_fod\n1\n", 1, 1, "did you mean 'detected_food'"),
    ("tick,scratchpad\n0,1\n", 1, 6, "written by the tree"),
    ("tick,density\n0,1\n1,x\n", 3, 3, "'x' is not a number"),
    ("tick,density\n0,1\n0,2\n", 3, 1, "does not follow tick 0"),
    ("density,density\n1,2\n", 1, 9, "given twice"),
    ("density\n1,2\n", 2, 1, "2 values"),
    ("density\n", 1, 1, "no rows"),
    ("density\n1e39\n", 2, 1, "not a finite single-precision"),
])
def test_bad_csv_is_a_located_error(text, line, col, words):
    with pytest.raises(TreeError) as err:
        read_inputs_csv(text, "x.csv")
    first = str(err.value).splitlines()[0]
    assert first.startswith(f"x.csv:{line}:{col}: ") and words in first, first


def _recording(tree, inputs, draws):
    """What a simulator records for one robot: the blackboard each tick started from, and the draws."""
    _, boards = run_trace(tree, inputs, lambda t, k: float(draws[t, k]))
    start = np.zeros_like(boards)
    start[:, 3:] = inputs
    start[1:, 1:3] = boards[:-1, 1:3]
    return start, boards[:, 0].astype(np.int8)


def test_replay_of_a_recording_is_the_trace_and_catches_divergence():
    rng = random.Random(3)
    for case in range(60):
        tree = random_tree(rng)
        inputs = random_inputs(np.random.default_rng(case), 20)
        draws = np.random.default_rng(case + 1000).random((20, 8), dtype=np.float32)
        start, motor = _recording(tree, inputs, draws)
        got = list(replay(tree, start, draws, motor))
        want = list(trace_inputs(tree, inputs, lambda t, k, d=draws: float(d[t, k])))
        assert [g.nodes for g in got] == [w.nodes for w in want]
        assert [g.after for g in got] == [w.after for w in want]
    bad = motor.copy()
    bad[5] = (bad[5] + 1) % 4
    with pytest.raises(ReplayError, match="tick 5"):
        list(replay(tree, start, draws, bad))


def test_jsonl_header_and_ticks():
    tree = parse_tree("seqm2(ifgecon(detected_food, 1), mf())")
    inputs, labels = read_inputs_csv("tick,detected_food\n4,1\n5,0\n", "x")
    lines = [json.loads(s) for s in jsonl_lines(tree, list(trace_inputs(tree, inputs, seeded_draw(0), labels)))]
    assert lines[0]["format"] == "kbt-trace-1" and [n["parent"] for n in lines[0]["nodes"]] == [-1, 0, 0]
    assert lines[1] == {"tick": 4, "status": "SUCCESS", "motors": 3,
                        "before": lines[1]["before"], "after": lines[1]["after"],
                        "nodes": [[0, "SUCCESS"], [1, "SUCCESS"], [2, "SUCCESS"]]}
    assert lines[1]["before"]["detected_food"] == 1 and lines[1]["after"]["motors"] == 3
    assert lines[2]["nodes"] == [[0, "FAILURE"], [1, "FAILURE"]]


def test_btlog_layout():
    tree = parse_tree("seqm2(ifgecon(detected_food, 1), mf())")
    inputs = np.zeros((3, 7), dtype=np.float32)
    inputs[1, 1] = 1
    data = btlog_bytes(tree, list(trace_inputs(tree, inputs, seeded_draw(0))))
    assert data.startswith(b"BTCPP4-FileLogger2\x01")
    log = read_btlog(data)
    assert '_uid="1"' in log.xml and '<ScriptCondition name="ScriptCondition" _uid="2"' in log.xml
    assert '<BehaviorTree ID="MainTree" _fullpath="">' in log.xml and "<TreeNodesModel>" in log.xml
    # tick 0 fails at the condition; tick 1 succeeds; tick 2 fails again
    assert [(u, s) for _, u, s in log.records] == [
        (1, 1), (2, 3), (2, 0), (1, 3), (1, 0),
        (1, 1), (2, 2), (3, 2), (2, 0), (3, 0), (1, 2), (1, 0),
        (1, 1), (2, 3), (2, 0), (1, 3), (1, 0)]
    offsets = [o for o, _, _ in log.records]
    assert offsets == sorted(offsets) and offsets[5] >= 500_000


def test_btlog_matches_behaviortree_cpp_file_logger(tmp_path):
    """The same runnable trees ticked by BT.CPP under its FileLogger: same XML nodes, same transitions."""
    client = pytest.importorskip("btcpp_client")
    import xml.etree.ElementTree as ET

    from test_btcpp import runnable_variant

    def nodes(xml: str):
        bt = ET.fromstring(xml).find("BehaviorTree")
        return [(el.tag, el.get("_uid"), el.get("code")) for el in bt.iter() if el is not bt]

    rng = random.Random(11)
    for case in range(25):
        tree = runnable_variant(random_tree(rng, max_depth=5), rng)
        inputs = random_inputs(np.random.default_rng(case), 15)
        mine = read_btlog(btlog_bytes(tree, list(trace_inputs(tree, inputs, seeded_draw(0)))))
        for attempt in range(3):
            # BT.CPP's FileLogger writes from its own thread while flush() is called from this one
            # (std::ofstream is not thread-safe): on a loaded machine a log can come out torn
            # mid-record.  That is the harness's race, not a transition: tick the case again.
            path = tmp_path / f"{case}-{attempt}.btlog"
            robot = client.BtcppRobot(tree, str(path))
            for row in inputs:
                robot.tick(row)
            try:
                theirs = client.wait_for_log(robot, path, len(mine.records), timeout=20.0)
                break
            except ValueError:
                if attempt == 2:
                    raise
        assert nodes(theirs.xml) == nodes(mine.xml)
        assert [(u, s) for _, u, s in theirs.records] == [(u, s) for _, u, s in mine.records], f"case {case}"


def test_cli_trace_terminal_json_btlog_and_show_status(tmp_path):
    csv = tmp_path / "in.csv"
    csv.write_text("tick,detected_food,delta_dist_food\n0,1,0.5\n1,0,-0.1\n")
    log = tmp_path / "t.btlog"
    r = kbt("trace", str(FIG5), "--inputs", str(csv), "--btlog", str(log))
    assert r.returncode == 0, r.stderr
    out = r.stdout.decode()
    assert "tick 0" in out and "tick 1" in out and "RUNNING" in out and "not ticked" in out
    assert read_btlog(log.read_bytes()).records
    r = kbt("trace", "-", "--inputs", str(csv), "--json", "--ticks", "1:", data=FIG5.read_bytes())
    assert r.returncode == 0, r.stderr
    lines = r.stdout.decode().splitlines()
    assert len(lines) == 2 and json.loads(lines[1])["tick"] == 1
    trace_file = tmp_path / "t.jsonl"
    trace_file.write_text(r.stdout.decode())
    r = kbt("show", str(FIG5), "--status", str(trace_file), "--tick", "1")
    assert r.returncode == 0, r.stderr
    assert "tick 1: root RUNNING, motors 3" in r.stdout.decode() and "FAILURE" in r.stdout.decode()
    r = kbt("show", str(ROOT / "trees" / "homing.bt"), "--status", str(trace_file), "--tick", "1")
    assert r.returncode == 2 and b"another tree" in r.stderr


def test_cli_trace_errors(tmp_path):
    r = kbt("trace", str(FIG5))
    assert r.returncode == 2 and b"--inputs" in r.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("tick,density\n0,zero\n")
    r = kbt("trace", str(FIG5), "--inputs", str(bad))
    assert r.returncode == 2 and r.stderr.decode().startswith(f"{bad}:2:3: density: 'zero' is not a number")
    r = kbt("trace", str(FIG5), "--inputs", str(bad), "--ticks", "x")
    assert r.returncode == 2


def test_cli_ticks_select_by_the_csvs_tick_numbers(tmp_path):
    csv = tmp_path / "in.csv"
    csv.write_text("tick,density\n10,0\n11,1\n12,0\n")
    r = kbt("trace", str(ROOT / "trees" / "forward.bt"), "--inputs", str(csv), "--json", "--ticks", "11:")
    assert r.returncode == 0, r.stderr
    assert [json.loads(s)["tick"] for s in r.stdout.decode().splitlines()[1:]] == [11, 12]

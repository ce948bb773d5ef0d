"""A real BehaviorTree.CPP 4 client for kbt's exports, through behaviortreepy.

kbt's move leaves are registered as stateful actions over the tree's one
blackboard (the other leaves are BT.CPP's own Script, ScriptCondition,
AlwaysSuccess/Failure); every blackboard entry is a double key.  The binding
registers no ports and no custom controls, so trees with KbtRepeat (a port) or
KbtProbm (a custom control) can be checked by BT.CPP's XML verifier only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kbt.convert import MOVE_IDS, to_btcpp
from kbt.nodes import ENTRIES, MOTORS, N_ENTRIES, Node, Prob, Repeat, Status, walk

bt = __import__("pytest").importorskip("behaviortreepy")

STATUS = {bt.NodeStatus.SUCCESS: Status.SUCCESS, bt.NodeStatus.FAILURE: Status.FAILURE,
          bt.NodeStatus.RUNNING: Status.RUNNING}
NAMES = [e.name for e in ENTRIES]


def runnable(tree: Node) -> bool:
    """Whether the binding can instantiate and tick the exported tree."""
    return not any(isinstance(n, Prob | Repeat) for n in walk(tree))


def factory() -> tuple[object, dict]:
    """A factory with kbt's custom leaves; holder['bb'] must be set to the tree's blackboard."""
    f = bt.BehaviorTreeFactory()
    holder: dict = {}

    def move(code: int):
        def tick(node):
            board = holder["bb"]
            if board.get_double("motors") != 0.0:
                return bt.NodeStatus.RUNNING
            board.set_double("motors", float(code))
            return bt.NodeStatus.SUCCESS
        return tick

    for code, ident in MOVE_IDS.items():
        fn = move(code)
        f.register_simple_stateful_action(ident, fn, fn)
    f.register_simple_decorator("KbtRepeat", lambda status, node: status)
    return f, holder


class BtcppRobot:
    """One robot's tree running in BehaviorTree.CPP."""

    def __init__(self, tree: Node, log_path: str | None = None):
        self.factory, self.holder = factory()
        board = bt.Blackboard.create()
        for name in NAMES:
            board.set_double(name, 0.0)
        self.tree = self.factory.create_tree_from_text(to_btcpp(tree), board)
        self.bb = self.tree.root_blackboard()
        self.holder["bb"] = self.bb
        self.logger = bt.FileLogger(self.tree, log_path) if log_path else None

    def tick(self, sensors) -> tuple[Status, list[float]]:
        self.bb.set_double("motors", 0.0)
        for i, v in zip(range(3, N_ENTRIES), sensors, strict=True):
            self.bb.set_double(NAMES[i], float(v))
        status = STATUS[self.tree.tick_exactly_once()]
        return status, [self.bb.get_double(n) for n in NAMES]

    def close(self) -> None:
        if self.logger is not None:
            self.logger.flush()
            self.logger = None


def wait_for_log(robot: BtcppRobot, path, records: int, timeout: float = 60.0):
    """BT.CPP's FileLogger writes from a background thread: flush until `records` are on disk (or give up).

    Time-bounded, not poll-counted: on a loaded machine the writer thread can lag by seconds."""
    import time

    from kbt.trace import read_btlog

    def complete() -> bool:
        try:
            return len(read_btlog(Path(path).read_bytes()).records) >= records
        except (OSError, ValueError):  # not there yet, or caught mid-record
            return False

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        robot.logger.flush()
        if complete():
            break
        time.sleep(0.01)
    robot.close()
    while not complete() and time.monotonic() < deadline:  # the last records, written on close
        time.sleep(0.01)
    return read_btlog(Path(path).read_bytes())


def run_btcpp(tree: Node, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As kbt.interp.run_trace: root statuses (ticks,) and blackboards after each tick (ticks, 10)."""
    robot = BtcppRobot(tree)
    statuses = np.zeros(len(inputs), dtype=np.int8)
    boards = np.zeros((len(inputs), N_ENTRIES), dtype=np.float64)
    for t, row in enumerate(np.asarray(inputs, dtype=np.float32)):
        s, board = robot.tick(row)
        statuses[t] = s
        boards[t] = board
    assert boards[:, MOTORS].min() >= 0
    return statuses, boards


def verify_xml(tree: Node) -> str | None:
    """BT.CPP's own parser and verifier on the export: None if it accepts it, else its message."""
    f, _ = factory()
    try:
        f.register_behavior_tree_from_text(to_btcpp(tree))
    except Exception as err:  # noqa: BLE001 -- the binding raises various RuntimeError types
        return str(err)
    return None

"""`kbt sim --coverage`: how often each node was ticked and what it returned, over runs and robots.

Coverage replays every recorded robot tick through the reference interpreter
(kbt.trace.replay: the blackboard the robot's tree saw and its probm draws),
so counts are exact and each tick's motor is checked against the simulation.
A node never ticked is not proven dead (that is `kbt simplify`'s job): it was
just never used in this world.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .format import format_tree
from .interp import Interpreter
from .nodes import Node
from .show import count_note, label
from .trace import ReplayError, TracingInterpreter, valid_ticks

COVERAGE_FORMAT = "kbt-coverage-1"


@dataclass
class Coverage:
    tree: Node
    counts: np.ndarray  # (n_nodes, 3) int64: SUCCESS, FAILURE, RUNNING per pre-order node
    runs: int = 0
    robots: int = 0
    robot_ticks: int = 0

    @classmethod
    def empty(cls, tree: Node) -> Coverage:
        return cls(tree, np.zeros((len(Interpreter(tree).nodes), 3), dtype=np.int64))

    @property
    def ticks(self) -> np.ndarray:
        return self.counts.sum(axis=1)

    def add_run(self, result) -> None:
        """Replay every robot of one recorded run (RunResult with blackboard and draws)."""
        t = result.trajectory
        if t is None or getattr(t, "blackboard", None) is None or getattr(t, "draws", None) is None:
            raise ReplayError("coverage needs runs recorded with blackboards and draws (Trajectory.blackboard)")
        robots = t.x.shape[1]
        for k in range(robots):
            ok = valid_ticks(t.time[:, k])
            self.robot_ticks += add_robot(self.tree, t.blackboard[ok, k], t.draws[ok, k], t.motor[ok, k],
                                          self.counts, where=f"run {result.run}, robot {k}")
        self.runs += 1
        self.robots = max(self.robots, robots)

    def to_json(self) -> dict:
        interp = Interpreter(self.tree)
        parents = [-1] * len(interp.nodes)
        for i, kids in enumerate(interp._kids):
            for c in kids:
                parents[c] = i
        rows = []
        for i, n in enumerate(interp.nodes):
            s, f, r = (int(v) for v in self.counts[i])
            rows.append({"id": i, "parent": parents[i], "label": label(n), "ticks": s + f + r, "success": s,
                         "failure": f, "running": r, "never_ticked": s + f + r == 0})
        return {"format": COVERAGE_FORMAT, "tree": format_tree(self.tree, compact=True).strip(), "runs": self.runs,
                "robots": self.robots, "robot_ticks": self.robot_ticks,
                "never_ticked": sum(r["never_ticked"] for r in rows), "nodes": rows}

    def notes(self) -> list[str | None]:
        return [count_note(int(s + f + r), int(s), int(f), int(r)) for s, f, r in self.counts]


def add_robot(tree: Node, blackboard: np.ndarray, draws: np.ndarray, motor: np.ndarray | None,
              counts: np.ndarray, where: str = "") -> int:
    """Count one robot's ticks into `counts`; returns the number of ticks."""
    interp = TracingInterpreter(tree, events=False, counts=counts)
    n_keys = draws.shape[1] if draws.ndim == 2 else 0
    for t in range(len(blackboard)):
        bb = [float(v) for v in blackboard[t]]
        bb[0] = 0.0
        row = draws[t]

        def draw(key: int, row=row, t=t) -> float:
            if key >= n_keys:
                raise ReplayError(f"{where}: tick {t}: no recorded draw for probm stream {key}")
            return float(row[key])

        interp.tick(bb, draw)
        if motor is not None and int(bb[0]) != int(motor[t]):
            raise ReplayError(f"{where}: tick {t}: the interpreter chose motor {int(bb[0])}, "
                              f"the simulation recorded {int(motor[t])}")
    return len(blackboard)


def coverage_of(tree: Node, results: Iterable) -> Coverage:
    cov = Coverage.empty(tree)
    for res in results:
        cov.add_run(res)
    return cov

"""The simulator's controller model for one robot, in plain Python: the reference the firmware is held to.

A line-by-line restatement of what kbt sim's kernels (kbt/sim/_kernels.py:
`median_region`, `gradient`, `before_tick`, `send`, `after_tick`) do for one
robot, in the same float64 arithmetic, distances in metres, with the tree
ticked by the reference interpreter (kbt/interp.py).  Inputs are events:
a region sample, a received message, a control step.  tests/test_firmware.py
drives this model and the firmware's host build with the same events and
compares them tick by tick.

Where the firmware differs by design (see README, kbt firmware):
  - distances are whole millimetres (estimate_distance), so a gradient
    distance is a sum of integers; the model adds metres in float64;
  - the changes of the moving averages are computed from exact integer sums
    in the firmware; the model subtracts float64 averages (a reordered but
    equal window can give a change of 1e-17 instead of 0);
  - density is float32 on the robot (the ATmega has no 64-bit double).
"""

from __future__ import annotations

import math

import numpy as np

from ..interp import Draw, Interpreter
from ..nodes import N_ENTRIES, Node

NEST, GAP, FOOD = 0, 1, 2


def due(count: int, now: int, rate_hz: int, ticks_per_sec: int = 31) -> bool:
    """The firmware's schedules: event number `count` is due at kilo_ticks `now` (since setup)."""
    return now * rate_hz >= count * ticks_per_sec


class ModelRobot:
    """One robot of kbt sim's model, event by event."""

    def __init__(self, tree: Node, start_region: int, *, median_window: int = 7, smoothing: int = 5,
                 hop_limit: int = 7, far: float = 0.5):
        self.interp = Interpreter(tree)
        self.hop_limit, self.far = hop_limit, far
        self.sense = [start_region] * median_window
        self.sense_ptr = 0
        self.carry = 0
        self.hops_f = self.hops_n = hop_limit
        self.dist_f = self.dist_n = far
        self.hist = [[far] * smoothing, [far] * smoothing, [0.0] * smoothing]
        self.hist_ptr = 0
        self.avg_f, self.avg_n, self.avg_d = far, far, 0.0
        self.bb = [0.0] * N_ENTRIES
        self.motor = 0
        self.signal = 0
        self.pickups = self.deliveries = 0
        self._clear_inbox()

    def _clear_inbox(self) -> None:
        self.in_hops_f = self.in_hops_n = float(1 << 40)
        self.in_dist_f = self.in_dist_n = math.inf
        self.in_any = False
        self.in_sig = False
        self.heard: dict[int, float] = {}

    def sample(self, region: int) -> None:
        self.sense[self.sense_ptr] = region
        self.sense_ptr = (self.sense_ptr + 1) % len(self.sense)

    def median(self) -> int:
        w = len(self.sense)
        n_nest = sum(1 for c in self.sense if c == NEST)
        n_gap = sum(1 for c in self.sense if c == GAP)
        if n_nest > w // 2:
            return NEST
        if n_nest + n_gap > w // 2:
            return GAP
        return FOOD

    def receive(self, sender: int, signal: int, hops_f: int, dist_f: float, hops_n: int, dist_n: float,
                d: float) -> None:
        """A message (as `send` delivers it): sender's raw gradients in metres, measured distance d in metres."""
        self.heard[sender] = d
        self.in_any = True
        if signal:
            self.in_sig = True
        cand = dist_f + d
        if hops_f < self.in_hops_f or (hops_f == self.in_hops_f and cand < self.in_dist_f):
            self.in_hops_f, self.in_dist_f = hops_f, cand
        cand = dist_n + d
        if hops_n < self.in_hops_n or (hops_n == self.in_hops_n and cand < self.in_dist_n):
            self.in_hops_n, self.in_dist_n = hops_n, cand

    def _gradient(self, in_region: bool, hops: float, dist: float) -> tuple[int, float]:
        if in_region:
            return 0, 0.0
        if self.in_any and hops < self.hop_limit:
            return int(hops) + 1, dist
        return self.hop_limit, self.far

    def tick(self, draw: Draw) -> None:
        """One control step: blackboard (before_tick), the tree, motors and signal (after_tick)."""
        region = self.median()
        in_food, in_nest = region == FOOD, region == NEST
        if self.carry == 0 and in_food:
            self.carry = 1
            self.pickups += 1
        elif self.carry == 1 and in_nest:
            self.carry = 0
            self.deliveries += 1
        self.hops_f, self.dist_f = self._gradient(in_food, self.in_hops_f, self.in_dist_f)
        self.hops_n, self.dist_n = self._gradient(in_nest, self.in_hops_n, self.in_dist_n)
        dens = 0.0
        for d in self.heard.values():
            d = max(d, 1e-6)
            dens += 1.0 / (math.pi * d * d)
        dens /= 1000.0
        p = self.hist_ptr
        self.hist[0][p], self.hist[1][p], self.hist[2][p] = self.dist_f, self.dist_n, dens
        self.hist_ptr = (p + 1) % len(self.hist[0])
        w = len(self.hist[0])
        sf = sn = sd = 0.0
        for j in range(w):
            sf += self.hist[0][j]
            sn += self.hist[1][j]
            sd += self.hist[2][j]
        af, an, ad = sf / w, sn / w, sd / w
        f32 = np.float32
        bb = self.bb
        bb[3] = float(f32(1.0 if self.in_sig else 0.0))
        bb[4] = float(f32(1.0 if in_food else 0.0))
        bb[5] = float(f32(self.carry))
        bb[6] = float(f32(ad))
        bb[7] = float(f32(ad - self.avg_d))
        bb[8] = float(f32(af - self.avg_f))
        bb[9] = float(f32(an - self.avg_n))
        self.avg_f, self.avg_n, self.avg_d = af, an, ad
        self._clear_inbox()
        self.interp.tick(bb, draw)
        self.motor = int(bb[0])
        self.signal = 1 if f32(bb[2]) > f32(0.5) else 0

    def message(self) -> tuple[int, int, float, int, float]:
        """(signal, hops to food, distance to food, hops to nest, distance to nest), metres, as `send` reads them."""
        return self.signal, self.hops_f, self.dist_f, self.hops_n, self.dist_n

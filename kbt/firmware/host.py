"""The firmware's host build, loaded with ctypes: robots driven one call at a time.

`Firmware(files)` compiles (or reuses) the host library of a program from
`kbt.firmware.program_files` and wraps kbt_host.c's API.  One library holds
one set of robots at a time (its state is the library's).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..nodes import N_ENTRIES
from .build import host_library

# Light emulation of kbt_host.c: mode 0 constant levels, 1 DLP pattern classes.
LIGHT_LEVELS, LIGHT_DLP = 0, 1
DLP_CODES = {"black": 0, "primary": 1, "secondary": 2, "magenta": 3}


class Probe(ctypes.Structure):
    """struct kbt_probe of controller.c (host layout)."""

    _fields_ = [("bb", ctypes.c_float * N_ENTRIES), ("n_ticks", ctypes.c_uint32), ("n_samples", ctypes.c_uint32),
                ("dist_food", ctypes.c_uint16), ("dist_nest", ctypes.c_uint16), ("deliveries", ctypes.c_uint16),
                ("pickups", ctypes.c_uint16), ("hops_food", ctypes.c_uint8), ("hops_nest", ctypes.c_uint8),
                ("carrying", ctypes.c_uint8), ("motor", ctypes.c_uint8), ("region", ctypes.c_uint8),
                ("n_heard", ctypes.c_uint8)]


@dataclass(frozen=True)
class RobotView:
    bb: tuple[float, ...]
    n_ticks: int
    n_samples: int
    hops_food: int
    hops_nest: int
    dist_food: int
    dist_nest: int
    carrying: int
    motor: int
    region: int
    deliveries: int
    pickups: int
    duty_left: int
    duty_right: int
    spinups: int
    color: int


_P = ctypes.POINTER
_D = np.ctypeslib.ndpointer


class Firmware:
    def __init__(self, files: dict[str, str], config=None):
        self.path: Path = host_library(files)
        self.config = config
        lib = ctypes.CDLL(str(self.path))
        self.lib = lib
        u8p = _P(ctypes.c_uint8)
        lib.kbt_host_new.argtypes = [ctypes.c_int, ctypes.c_uint64]
        lib.kbt_host_new.restype = ctypes.c_int
        lib.kbt_host_set_light.argtypes = [ctypes.c_int, ctypes.c_int16, ctypes.c_int16, ctypes.c_int16]
        lib.kbt_host_set_region.argtypes = [ctypes.c_int, ctypes.c_int]
        lib.kbt_host_set_wheel_phase.argtypes = [ctypes.c_int, ctypes.c_uint16]
        lib.kbt_host_boot.argtypes = [ctypes.c_int, ctypes.c_uint32]
        lib.kbt_host_loop.argtypes = [ctypes.c_int, ctypes.c_uint32]
        lib.kbt_host_tx.argtypes = [ctypes.c_int, u8p]
        lib.kbt_host_tx.restype = ctypes.c_int
        lib.kbt_host_rx.argtypes = [ctypes.c_int, u8p, ctypes.c_uint8, ctypes.c_uint8]
        lib.kbt_host_probe.argtypes = [ctypes.c_int, ctypes.c_void_p]
        lib.kbt_host_motors.argtypes = [ctypes.c_int, _P(ctypes.c_uint32)]
        lib.kbt_host_rand_state.argtypes = [ctypes.c_int]
        lib.kbt_host_rand_state.restype = ctypes.c_uint32
        lib.kbt_host_counts.argtypes = [_D(np.uint16, flags="C"), _D(np.uint16, flags="C")]
        lib.kbt_world_config.argtypes = [_D(np.float64, flags="C")]
        lib.kbt_world_boot.argtypes = [_D(np.float64, flags="C"), _D(np.float64, flags="C")]
        # the per-step call takes raw addresses (kbt.firmware.sim checks the arrays' types once):
        # numpy's ndpointer checks would cost more than the step's C work
        lib.kbt_world_step.argtypes = [ctypes.c_int64] + [ctypes.c_void_p] * 8
        self.n = 0

    # -- robots
    def new(self, n: int, seed: int = 0) -> None:
        if self.lib.kbt_host_new(n, seed % 2**64) != 0:
            raise MemoryError("kbt firmware host: out of memory")
        self.n = n
        self.set_light_for(self.config)

    def set_light_for(self, config) -> None:
        """The light the program's classifier expects: DLP colour classes, or ambient levels."""
        if config is None or config.classifier == "dlp":
            nest = DLP_CODES[config.dlp_nest] if config else 3
            food = DLP_CODES[config.dlp_food] if config else 1
            gap = next(c for c in DLP_CODES.values() if c not in (nest, food))
            self.lib.kbt_host_set_light(LIGHT_DLP, nest, gap, food)
        else:
            lo, hi = config.ambient_nest_below, config.ambient_food_above
            self.lib.kbt_host_set_light(LIGHT_LEVELS, max(lo - 1, 0), (lo + hi) // 2, min(hi + 1, 1023))

    def set_light(self, mode: int, nest: int, gap: int, food: int) -> None:
        self.lib.kbt_host_set_light(mode, nest, gap, food)

    def set_region(self, r: int, region: int) -> None:
        self.lib.kbt_host_set_region(r, region)

    def set_wheel_phase(self, r: int, us: int) -> None:
        self.lib.kbt_host_set_wheel_phase(r, us)

    def boot(self, r: int, ticks: int = 0) -> None:
        self.lib.kbt_host_boot(r, ticks)

    def loop(self, r: int, ticks: int) -> None:
        self.lib.kbt_host_loop(r, ticks)

    def tx(self, r: int) -> bytes | None:
        buf = (ctypes.c_uint8 * 12)()
        got = self.lib.kbt_host_tx(r, buf)
        if got < 0:
            raise AssertionError("the firmware sent a message with a bad CRC")
        return bytes(buf) if got else None

    def rx(self, r: int, data: bytes, mm: int, type_: int = 0) -> None:
        buf = (ctypes.c_uint8 * 9).from_buffer_copy(bytes(data[:9]))
        self.lib.kbt_host_rx(r, buf, type_, mm)

    def rand_state(self, r: int) -> int:
        return int(self.lib.kbt_host_rand_state(r))

    def view(self, r: int) -> RobotView:
        p = Probe()
        self.lib.kbt_host_probe(r, ctypes.byref(p))
        m = (ctypes.c_uint32 * 4)()
        self.lib.kbt_host_motors(r, m)
        return RobotView(tuple(float(x) for x in p.bb), p.n_ticks, p.n_samples, p.hops_food, p.hops_nest,
                         p.dist_food, p.dist_nest, p.carrying, p.motor, p.region, p.deliveries, p.pickups,
                         m[0], m[1], m[2], m[3])

    def counts(self) -> tuple[np.ndarray, np.ndarray]:
        d = np.zeros(self.n, dtype=np.uint16)
        p = np.zeros(self.n, dtype=np.uint16)
        self.lib.kbt_host_counts(d, p)
        return d, p


def xorshift_draws(state: int):
    """The host's rand_soft stream from `state` (kbt_host.c), as the controller's probm draws:
    two bytes a draw, high first, r = (hi << 8 | lo) / 65536."""
    x = state

    def byte() -> int:
        nonlocal x
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        return x >> 24

    def draw(key: int) -> float:
        hi = byte()
        lo = byte()
        return ((hi << 8) | lo) / 65536.0

    return draw

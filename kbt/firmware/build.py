"""Compiling a program of `kbt firmware`: for the ATmega328P (sizes) and for the host (simulation)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import KbtError, UsageError
from . import AVR_FLAGS, FLASH_LIMIT, RAM_BYTES, c_source

INSTALL_AVR = "apt-get install gcc-avr avr-libc binutils-avr"
INSTALL_CC = "apt-get install gcc, or set CC"


class ToolMissing(KbtError):
    """A compiler kbt needs is not installed."""


def _tool(name: str, install: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise ToolMissing(f"{name} not found: install it ({install})")
    return path


def _write(files: dict[str, str], where: Path) -> None:
    for name, text in files.items():
        (where / name).parent.mkdir(parents=True, exist_ok=True)
        (where / name).write_text(text, encoding="utf-8")


def _run(cmd: list[str], where: Path, what: str) -> str:
    proc = subprocess.run(cmd, check=False, cwd=where, capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr or proc.stdout).strip().splitlines()
        raise KbtError(f"{what} failed: {' '.join(cmd[:1])}: {first[0] if first else 'exit ' + str(proc.returncode)}")
    return proc.stdout


@dataclass(frozen=True)
class AvrSize:
    """avr-size of the program linked with kbt's kilolib stand-in (kilolib's own code not counted)."""

    compiler: str
    text: int
    data: int
    bss: int
    tr_size: int
    tree_budget: int
    stack_budget: int

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss

    @property
    def ram_program(self) -> int:
        """RAM besides the tree's image."""
        return self.ram - self.tr_size

    @property
    def ram_budgeted(self) -> int:
        """The program's RAM with the tree pool and the stack at their budgets (kbt size's figures)."""
        return self.ram_program + self.tree_budget + self.stack_budget

    @property
    def ok(self) -> bool:
        return self.flash <= FLASH_LIMIT and self.ram_budgeted <= RAM_BYTES

    def as_dict(self) -> dict:
        return {"compiler": self.compiler, "flags": list(AVR_FLAGS), "text": self.text, "data": self.data,
                "bss": self.bss, "flash": self.flash, "flash_limit": FLASH_LIMIT, "ram": self.ram,
                "ram_program": self.ram_program, "tree_budget": self.tree_budget, "stack_budget": self.stack_budget,
                "ram_budgeted": self.ram_budgeted, "ram_limit": RAM_BYTES, "ok": self.ok,
                "note": "linked with kbt's kilolib stand-in: kilolib's own code and variables are not counted"}


def avr_size(files: dict[str, str], tr_size: int, tree_budget: int, stack_budget: int) -> AvrSize:
    """Build the program for the ATmega328P against kbt's kilolib declarations and read avr-size."""
    cc = _tool("avr-gcc", INSTALL_AVR)
    size = _tool("avr-size", INSTALL_AVR)
    with tempfile.TemporaryDirectory(prefix="kbt-avr-") as tmp:
        where = Path(tmp)
        _write(files, where)
        _run([cc, *AVR_FLAGS, "-Werror", "-I.", "-Ikbt_kilolib", "-o", "prog.elf", "controller.c", "bt.c",
              "kbt_kilolib/kilolib_stub.c"], where, "the AVR build")
        out = _run([size, "-A", "prog.elf"], where, "avr-size")
        version = _run([cc, "-dumpversion"], where, "avr-gcc -dumpversion").strip()
    sections = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    return AvrSize(f"avr-gcc {version}", sections.get(".text", 0), sections.get(".data", 0),
                   sections.get(".bss", 0), tr_size, tree_budget, stack_budget)


def host_compiler() -> str:
    cc = os.environ.get("CC") or "cc"
    path = shutil.which(cc) or (shutil.which("gcc") if "CC" not in os.environ else None)
    if path is None:
        raise ToolMissing(f"no C compiler ({cc}) for the host build of the firmware: install one ({INSTALL_CC})")
    return path


def _cache_dir() -> Path:
    """kbt's per-user cache (as kbt.sim.native's): $KBT_CACHE_DIR, else $XDG_CACHE_HOME/kbt, else ~/.cache/kbt."""
    if os.environ.get("KBT_CACHE_DIR"):
        return Path(os.environ["KBT_CACHE_DIR"]) / "firmware"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "kbt" / "firmware"


HOST_FLAGS = ("-std=gnu99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Werror",
              "-DKBT_HOST", "-ffp-contract=off")


def host_library(files: dict[str, str]) -> Path:
    """The program with kbt's host kilolib, compiled into a shared library (cached by content)."""
    cc = host_compiler()
    sources = dict(files) | {"kbt_host.c": c_source("kbt_host.c")}
    key = hashlib.sha256()
    for name in sorted(sources):
        key.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    key.update(" ".join((cc, *HOST_FLAGS, sys.platform)).encode())
    digest = key.hexdigest()[:24]
    suffix = ".dll" if sys.platform == "win32" else ".so"
    for cache in (_cache_dir(), Path(tempfile.gettempdir()) / f"kbt-firmware-{os.getuid() if hasattr(os, 'getuid') else 0}"):
        lib = cache / f"fw-{digest}{suffix}"
        if lib.exists():
            return lib
        try:
            cache.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(prefix="kbt-host-", dir=cache) as tmp:
                where = Path(tmp)
                _write(sources, where)
                _run([cc, *HOST_FLAGS, "-I.", "-Ikbt_kilolib", "-o", "fw" + suffix, "controller.c", "bt.c",
                      "kbt_host.c", "-lm"], where, "the host build of the firmware")
                os.replace(where / ("fw" + suffix), lib)
            return lib
        except OSError:
            continue
    raise UsageError("cannot write the host build of the firmware: no writable cache folder (set KBT_CACHE_DIR)")

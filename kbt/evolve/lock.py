"""One process at a time in a run directory.

`RunLock(dir)` holds an exclusive `flock` on `dir/.lock` from before the
checkpoint is looked at until the command ends (a new run, `--resume`,
`kbt report --reevaluate`).  The kernel drops the lock when its holder
exits, however it exits (SIGKILL included), so a stale lock cannot block a
resume.  The file names its holder (pid, host, command, start time) for the
error the second process prints.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Self

from ..errors import UsageError

LOCK = ".lock"


class RunLock:
    def __init__(self, run_dir: str | os.PathLike, what: str = "kbt evolve"):
        self.dir = Path(run_dir)
        self.what = what
        self.fd: int | None = None

    def __enter__(self) -> Self:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise UsageError(f"{self.dir}: exists and is not a directory") from None
        except OSError as err:
            raise UsageError(f"{self.dir}: cannot create the run directory: {err.strerror}") from None
        path = self.dir / LOCK
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise UsageError(f"{path}: cannot open the run directory's lock: {err.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            # The holder writes its name just after taking the lock: give it a moment to appear.
            holder, deadline = _holder(fd), time.monotonic() + 1.0
            while holder is None and time.monotonic() < deadline:
                time.sleep(0.02)
                holder = _holder(fd)
            holder = holder or "another kbt process (it has not written its name yet)"
            os.close(fd)
            raise UsageError(f"{self.dir}: in use by {holder}; wait for it to end, or choose another "
                             "run directory") from None
        except OSError as err:
            os.close(fd)
            raise UsageError(f"{path}: cannot lock the run directory: {err.strerror}") from None
        info = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.what,
                "argv": " ".join(sys.argv[1:])[:300], "since": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        except OSError:
            pass  # the lock holds without its description
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the flock
            self.fd = None


def _holder(fd: int) -> str | None:
    """Who holds the lock, as written in the lock file; None while it has written nothing readable."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        from .run import header_safe

        return header_safe(f"{info['command']} (pid {info['pid']} on {info['host']}, since {info['since']}: "
                           f"{info['argv']})")
    except (OSError, ValueError, TypeError, KeyError):
        return None

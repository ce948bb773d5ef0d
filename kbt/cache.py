"""kbt's per-user cache directory: `$KBT_CACHE_DIR`, else `$XDG_CACHE_HOME/kbt`, else `~/.cache/kbt`.

It holds what kbt builds once and reuses: the simulator core (kbt.sim.native)
and the tree parser's tables (kbt.parse).  Entries are named by a hash of
what they were built from and moved into place atomically, so concurrent
processes never read a half-written one, and a stale entry is never used.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    if os.environ.get("KBT_CACHE_DIR"):
        return Path(os.environ["KBT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "kbt"

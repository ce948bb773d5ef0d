"""kbt's per-user cache directory: `$KBT_CACHE_DIR`, else `$XDG_CACHE_HOME/kbt`, else `~/.cache/kbt`.

It holds what kbt builds once and reuses: the simulator core (kbt.sim.native)
and the tree parser's tables (kbt.parse).  Entries are named by a hash of
what they were built from and moved into place atomically, so concurrent
processes never read a half-written one, and a stale entry is never used.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence

TYPE_CHECKING = False
if TYPE_CHECKING:
    from pathlib import Path

# hashlib loads OpenSSL (about 4 ms of a process's start-up); CPython's own SHA-256 gives the same
# digests (tests/test_startup.py compares them) and loads in a tenth of that.
try:
    from _sha256 import sha256  # CPython 3.11
except ImportError:  # pragma: no cover (other Pythons)
    try:
        from _sha2 import sha256  # CPython 3.12+
    except ImportError:
        from hashlib import sha256

__all__ = ["cache_dir", "cache_folder", "find_spec", "remembered_digest", "sha256"]

# A file changed less than this long ago may change again without its times moving (timestamps are
# as coarse as a clock tick), so a digest of it is not remembered (git's "racy" files).
FRESH_NS = 2_000_000_000


def cache_dir() -> Path:
    """$KBT_CACHE_DIR, else $XDG_CACHE_HOME/kbt, else ~/.cache/kbt."""
    from pathlib import Path

    return Path(cache_folder())


def cache_folder() -> str:
    """cache_dir() as a string, without importing pathlib (with urllib.parse: 7 ms of a plain `kbt sim`'s
    start-up): what kbt's own start reads and writes its caches with."""
    env = os.environ
    key = (env.get("KBT_CACHE_DIR"), env.get("XDG_CACHE_HOME"), env.get("HOME"))
    hit = _cache_dirs.get(key)
    if hit is None:
        hit = _cache_folder()
        if key[2] is not None:  # (a function of these three: Path.home() is $HOME when it is set)
            if len(_cache_dirs) >= 16:
                _cache_dirs.clear()
            _cache_dirs[key] = hit
    return hit


_cache_dirs: dict[tuple, str] = {}  # cache_folder() by its environment: a start asks a few times (75 us each)


def _cache_folder() -> str:
    if os.environ.get("KBT_CACHE_DIR"):
        return os.environ["KBT_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        home = os.path.expanduser("~")  # Path.home(), which says so when there is none:
        if home.startswith("~"):
            raise RuntimeError("Could not determine home directory.")
        base = os.path.join(home, ".cache")
    return os.path.join(base, "kbt")


def remembered_digest(paths: Sequence[str | os.PathLike], extra: str, compute: Callable[[], str]) -> str:
    """`compute()`, a hex digest of the files `paths` (and of `extra`), remembered by the files' identity.

    The memo (`stamps/` in the cache) is named by each file's path, device, inode, size, modification
    and change times (the change time moves on every write, and `touch` cannot set it back) and by
    `extra`, so any change to a file, or to `extra`, looks for another memo and computes again.  Files
    changed in the last FRESH_NS are not remembered; an unreadable or malformed memo is computed again.
    """
    try:
        stats = [os.stat(p) for p in paths]
    except OSError:
        return compute()
    if not stats:
        return compute()
    sig = "\0".join(f"{p}\0{s.st_dev}\0{s.st_ino}\0{s.st_size}\0{s.st_mtime_ns}\0{s.st_ctime_ns}"
                    for p, s in zip(paths, stats))
    memo = os.path.join(cache_folder(), "stamps",
                        sha256(f"{sig}\0\0{extra}".encode("utf-8", "surrogateescape")).hexdigest()[:32])
    try:
        with open(memo, "rb") as f:  # (bytes: an "ascii" text would load that codec, 0.4 ms)
            known = f.read()
    except OSError:
        known = b""
    if len(known) == 64 and known.strip(b"0123456789abcdef") == b"":
        return known.decode()
    digest = compute()
    if time.time_ns() - max(max(s.st_mtime_ns, s.st_ctime_ns) for s in stats) > FRESH_NS:
        store(memo, digest.encode())
    return digest


def store(path: str | os.PathLike, data: bytes, prefix: str = ".") -> None:
    """Write a cache file atomically (a temporary file beside it, then a rename), quietly: a cache that
    cannot be written only costs the time it would have saved."""
    import tempfile

    tmp = None
    try:
        folder = os.path.dirname(path) or "."
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=folder)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def find_spec(name: str):
    """importlib.util.find_spec(name), without importing importlib.util (with contextlib and warnings, 2 ms
    of a plain `kbt sim`'s start): for a top-level module not imported yet, the first spec sys.meta_path's
    finders give, as the import system asks them; anything else is importlib's to answer."""
    finders = sys.meta_path
    if name in sys.modules or "." in name or not finders or not all(hasattr(f, "find_spec") for f in finders):
        import importlib.util

        return importlib.util.find_spec(name)
    for finder in finders:
        spec = finder.find_spec(name, None, None)
        if spec is not None:
            return spec
    return None

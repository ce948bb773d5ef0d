"""The standard streams of a kbt process, guarded in one place for every command.

A closed stdin/stdout (`<&-`, `>&-`) or a stdout that cannot be written
(`> /dev/full`) becomes one line naming the stream and exit 2
(`kbt.errors.StreamError`), not an AttributeError or an OSError traceback.
SIGTERM unwinds like Ctrl-C (`kbt.errors.Terminated`), so temporary files are
removed and worker processes stopped on the way out.
"""

from __future__ import annotations

import errno
import io
import os
import sys

try:
    # The signal module's own functions without its enums (building them is 1 ms of every start); the same
    # calls, with plain numbers for the signals and the default and ignore handlers.
    import _signal as signal
except ImportError:  # pragma: no cover (other Pythons)
    import signal

from kbt.errors import StreamError, Terminated

_NAMES = {0: "standard input", 1: "standard output", 2: "standard error"}


class _GuardedRaw(io.RawIOBase):
    """fd `fd`, with OS errors turned into StreamError; after the first failure writes are dropped
    (so the interpreter's final flush cannot fail again)."""

    def __init__(self, fd: int, closed: bool = False):
        super().__init__()
        self._fd, self._closed_stream, self._failed = fd, closed, False

    def fileno(self) -> int:
        return self._fd

    def isatty(self) -> bool:
        return not self._closed_stream and os.isatty(self._fd)

    def readable(self) -> bool:
        return self._fd == 0

    def writable(self) -> bool:
        return self._fd != 0

    def readinto(self, b) -> int:
        if self._closed_stream:
            raise StreamError(f"kbt: {_NAMES[self._fd]} is closed")
        try:
            data = os.read(self._fd, len(b))
        except OSError as err:
            raise StreamError(f"kbt: {_NAMES[self._fd]}: cannot read: {err.strerror}") from None
        b[: len(data)] = data
        return len(data)

    def write(self, b) -> int:
        if self._failed:
            return len(b)
        if self._closed_stream:
            self._failed = True
            raise StreamError(f"kbt: {_NAMES[self._fd]} is closed: nothing can be written")
        try:
            return os.write(self._fd, b)
        except BrokenPipeError:
            self._failed = True
            raise
        except OSError as err:
            self._failed = True
            raise StreamError(f"kbt: {_NAMES[self._fd]}: cannot write: {err.strerror}") from None


def _fd_open(fd: int) -> bool:
    try:
        os.fstat(fd)
        return True
    except OSError as err:
        return err.errno != errno.EBADF


def _occupy(fd: int) -> None:
    """Put /dev/null on a closed fd, so that no file kbt opens later lands on it."""
    null = os.open(os.devnull, os.O_RDWR)
    if null != fd:
        os.dup2(null, fd)
        os.close(null)


def guard_streams() -> None:
    """Replace the process's real stdin/stdout by guarded ones (not streams a test harness put there)."""
    closed = {}
    for fd in (0, 1, 2):
        closed[fd] = not _fd_open(fd)
        if closed[fd]:
            _occupy(fd)
    if sys.stdout is sys.__stdout__:
        old = sys.stdout
        raw = _GuardedRaw(1, closed[1] or old is None)
        sys.stdout = io.TextIOWrapper(
            io.BufferedWriter(raw), encoding=getattr(old, "encoding", None) or "utf-8",
            errors=getattr(old, "errors", None) or "strict",
            line_buffering=bool(old is not None and raw.isatty()))
        sys.__stdout__ = sys.stdout
    if sys.stdin is sys.__stdin__:
        old = sys.stdin
        sys.stdin = io.TextIOWrapper(io.BufferedReader(_GuardedRaw(0, closed[0] or old is None)),
                                     encoding=getattr(old, "encoding", None) or "utf-8",
                                     errors=getattr(old, "errors", None) or "strict")
        sys.__stdin__ = sys.stdin
    if sys.stderr is None:
        sys.stderr = sys.__stderr__ = io.TextIOWrapper(io.BufferedWriter(_GuardedRaw(2)), encoding="utf-8",
                                                       errors="backslashreplace", line_buffering=True)


def _terminate(signum, frame) -> None:
    raise Terminated()


def catch_sigterm() -> None:
    """SIGTERM raises `Terminated` in the main thread (where the default would end the process at once).

    signal.signal refuses (ValueError) in any other thread: that is the test, without importing threading."""
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        try:
            signal.signal(signal.SIGTERM, _terminate)
        except ValueError:  # (not the main thread)
            pass


def ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from here on (main thread only): the process is on its way out."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except ValueError:  # (not the main thread: signal.signal refuses there)
            return


def flush_stdout() -> StreamError | None:
    """Flush stdout now (rather than at exit, where a failure could no longer change the exit code)."""
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
    except StreamError as err:
        return err
    except (BrokenPipeError, ValueError):
        pass
    return None

"""A kbt process's frame, without click: its streams and signals, and kbt's errors as a line and an exit code.

`kbt.cli.group` (the click commands) and the click-free `kbt sim` (kbt.cli.simrun) both run through
these, so an error reads and exits alike on either path.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable

from kbt.errors import KbtError, StreamError, Terminated

from .streams import catch_sigterm, flush_stdout, guard_streams, ignore_signals

# click.echo removes these (ANSI styles) from what it writes to a stream that is not a terminal.  Each
# starts with ESC: only a message holding one needs the expression (compiled then: 0.3 ms of a start).
_ANSI = r"\033\[[0-?]*[ -/]*[@-~]"

# What `report` turns into a message and an exit code.
ERRORS = (KbtError, Terminated, MemoryError, BrokenPipeError, KeyboardInterrupt)


def say(message: str) -> None:
    """click.echo(message, err=True) without click: a line on stderr, flushed, styles removed off a terminal."""
    stream = sys.stderr
    if stream is None:
        return
    out = message + "\n"
    try:
        tty = stream.isatty()
    except Exception:  # noqa: BLE001 (as click: a stream that cannot say is not a terminal)
        tty = False
    if not tty and "\033" in out:
        out = re.sub(_ANSI, "", out)
    stream.write(out)
    stream.flush()


def report(err: BaseException, echo: Callable[[str], None] = say) -> int:
    """Say what went wrong (one of ERRORS, raised by a command) and return the process's exit code."""
    if isinstance(err, KbtError):
        echo(str(err))
        return err.exit_code
    if isinstance(err, Terminated):
        echo("kbt: terminated")
        exit_after_stopped_pool(err.exit_code)
        return err.exit_code
    if isinstance(err, MemoryError):
        echo("kbt: out of memory (a smaller input or fewer --runs/--workers may fit)")
        return 2
    if isinstance(err, BrokenPipeError):
        # The reader of a pipeline went away (`kbt fmt x | head`): not an error.
        sys.stderr.close()
        return 0
    if isinstance(err, KeyboardInterrupt):
        echo("kbt: interrupted")
        exit_after_stopped_pool(130)
        return 130
    raise TypeError(f"not one of kbt's errors: {err!r}")


def exit_after_stopped_pool(code: int) -> None:
    """Exit now, skipping exit hooks, if a worker pool was stopped mid-task (everything of ours is cleaned up
    by then): a worker terminated while sending a large result (`kbt sim --record`) leaves half a message in
    the pool's pipe, and concurrent.futures' exit hook would wait for the rest forever."""
    workers = sys.modules.get("kbt.workers")
    if workers is not None and workers.stopped_mid_task:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001, S110 (leaving anyway)
                pass
        os._exit(code)


class own_process:  # (lower case: a context manager, `with own_process():`, as the function it was)
    """The frame of a command run as a process of its own (not a test harness calling main with its own
    streams): guarded streams and SIGTERM on the way in; on the way out, signals ignored and stdout flushed
    (here, not at exit: a full disk must still change the exit code).  (A class, not contextlib's
    decorator: contextlib is 1 ms of a plain `kbt sim`'s start-up.)"""

    def __init__(self, echo: Callable[[str], None] = say):
        self.echo = echo

    def __enter__(self) -> None:
        self.own = sys.stdout is sys.__stdout__
        guard_streams()
        if self.own:
            catch_sigterm()

    def __exit__(self, kind, err, traceback) -> bool:
        try:
            # a StreamError outside a command (click: while parsing the command line, --help, --version)
            if isinstance(err, StreamError):
                self.echo(str(err))
                sys.exit(err.exit_code)
        finally:
            # The command is over: a signal now must not kill the process with its default action
            # (exit -2/-15 after the outputs are complete, or half-way through the interpreter's exit).
            if self.own:
                ignore_signals()
            failed = flush_stdout()
            if failed is not None:
                self.echo(str(failed))
                sys.exit(failed.exit_code)
        return False

"""Process-wide state a test must not leave behind for the tests after it.

kbt's own-process frame (kbt.cli.process.own_process) ignores SIGINT and SIGTERM once a
command is over, as a process on its way out should.  A test that runs a command in the
test process with the real stdout would leave the test process ignoring them, and
every child it starts later would inherit SIG_IGN (a child starts with an ignored
signal still ignored), so a Ctrl-C test run afterwards in the same worker would see
its `kbt sim` ignore Ctrl-C.  Each test gets the handlers it found back.
"""

from __future__ import annotations

import signal

import pytest

_HELD = (signal.SIGINT, signal.SIGTERM)


@pytest.fixture(autouse=True)
def _signal_handlers_restored():
    before = {sig: signal.getsignal(sig) for sig in _HELD}
    yield
    for sig, handler in before.items():
        if signal.getsignal(sig) is not handler and handler is not None:
            signal.signal(sig, handler)

"""Signals with real processes (issue 13: H1, H2, L5, L6).

`kbt sim --workers 2` is started in its own process group, as a terminal
starts it, and signalled as a terminal would: Ctrl-C once (exit 130 long
before the simulation's end, nothing left running), twice in quick
succession (no deadlock), SIGTERM (exit 143, no temporary file), and SIGKILL
of the parent alone (the workers leave when orphaned, as evolve's do).
The waits below are bounds on liveness (a hang fails the test), not speed
measurements.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"
HANG = 60.0  # s: a process still alive this long after being told to stop has hung


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _workers(pid: int) -> list[int]:
    found = []
    for c in _children(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes():
                found.append(c)
        except OSError:
            pass
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_gone(pids, bound: float = HANG) -> list[int]:
    end = time.monotonic() + bound
    while time.monotonic() < end:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _start_sim(tmp_path: Path, *extra: str, runs: int = 4000) -> tuple[subprocess.Popen, list[int]]:
    """A long `kbt sim --workers 2` (4000 runs: minutes on 2 cores), once both workers are simulating."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # As a terminal starts a foreground job: its signals at their default actions, whatever this test
    # process inherited (a child starts with an ignored signal still ignored, a handler reset; a shell
    # without job control starts a background job, such as `bash .ci/run &`, with SIGINT ignored).
    held = {sig: signal.signal(sig, signal.SIG_DFL) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        p = subprocess.Popen([sys.executable, "-m", "kbt", "sim", str(FIG5), "--runs", str(runs), "--workers",
                              "2", *extra], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, start_new_session=True)
    finally:
        for sig, handler in held.items():
            signal.signal(sig, handler)
    end = time.monotonic() + HANG
    while time.monotonic() < end and len(_workers(p.pid)) < 2:
        time.sleep(0.1)
    workers = _workers(p.pid)
    assert len(workers) == 2, "the workers did not start"
    time.sleep(2.0)  # inside the first batches
    return p, workers


def _finish(p: subprocess.Popen) -> tuple[int, str]:
    try:
        rc = p.wait(HANG)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        pytest.fail("kbt sim hung after the signal")
    with p.stderr:
        return rc, p.stderr.read().decode()


def test_one_ctrl_c_stops_at_once_and_leaves_nothing_running(tmp_path):
    p, workers = _start_sim(tmp_path)
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    rc, err = _finish(p)
    took = time.monotonic() - t0
    assert rc == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert took < 10, f"exit took {took:.1f} s after Ctrl-C"  # finishing the simulation takes minutes
    assert _wait_gone(workers, 10) == []


def test_two_quick_ctrl_c_do_not_deadlock(tmp_path):
    p, workers = _start_sim(tmp_path)
    os.killpg(p.pid, signal.SIGINT)
    time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    time.sleep(0.3)
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    rc, err = _finish(p)
    assert rc == 130, err
    assert "Traceback" not in err, err
    assert _wait_gone(workers, 10) == []


def test_sigterm_exits_143_and_leaves_no_temporary_file(tmp_path):
    p, workers = _start_sim(tmp_path, "--record", "out.npz", runs=400)
    p.send_signal(signal.SIGTERM)  # the parent only, as `kill PID` does
    rc, err = _finish(p)
    assert rc == 143, err
    assert "terminated" in err and "Traceback" not in err, err
    assert _wait_gone(workers, 10) == []
    assert list(tmp_path.iterdir()) == []


def test_sigterm_on_the_fast_path_exits_143(tmp_path):
    # a plain `kbt sim` runs without click (kbt.cli.simrun), its SIGTERM handler installed as click's path does
    p, workers = _start_sim(tmp_path, runs=400)
    p.send_signal(signal.SIGTERM)
    rc, err = _finish(p)
    assert rc == 143, err
    assert "terminated" in err and "Traceback" not in err, err
    assert _wait_gone(workers, 10) == []


def test_workers_leave_when_the_parent_is_killed(tmp_path):
    p, workers = _start_sim(tmp_path)
    p.kill()  # SIGKILL: the parent cannot clean up
    _finish(p)
    assert _wait_gone(workers, 20) == [], "orphaned workers live on"


def test_sigterm_during_an_atomic_write_removes_the_temporary_file(tmp_path):
    # The signal arrives while the data is being written (here: at the fsync), the real handler runs.
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        from kbt.cli.streams import catch_sigterm
        from kbt.errors import Terminated
        import kbt.io as kio
        catch_sigterm()
        real = os.fsync
        def fsync(fd):
            os.kill(os.getpid(), signal.SIGTERM)
            real(fd)
        kio.os.fsync = fsync
        try:
            kio.write_atomic({str(tmp_path / "big.npz")!r}, b"x" * (8 << 20))
        except Terminated:
            sys.exit(143)
        sys.exit(0)
    """)
    res = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True, timeout=60)
    assert res.returncode == 143, res.stderr
    assert list(tmp_path.iterdir()) == []


def test_workers_note_above_the_core_count():
    from kbt.workers import cpu_count, workers_note

    assert workers_note(cpu_count()) is None
    note = workers_note(cpu_count() + 1)
    assert note and f"--workers {cpu_count() + 1}" in note


def test_signal_handlers_are_set_in_the_main_thread_only():
    # kbt.cli.streams asks signal.signal itself (it refuses in any other thread), not threading
    script = textwrap.dedent(f"""
        import signal, sys, threading
        sys.path.insert(0, {str(ROOT)!r})
        from kbt.cli.streams import catch_sigterm, ignore_signals
        seen = []
        def elsewhere():
            catch_sigterm()
            seen.append((signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)))
            ignore_signals()
            seen.append((signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)))
        t = threading.Thread(target=elsewhere)
        t.start()
        t.join()
        plain = (signal.SIG_DFL, signal.default_int_handler)
        catch_sigterm()
        mine = (signal.getsignal(signal.SIGTERM).__name__, signal.getsignal(signal.SIGINT) is signal.default_int_handler)
        ignore_signals()
        print(seen == [plain, plain], mine, signal.getsignal(signal.SIGTERM) == signal.getsignal(signal.SIGINT) == signal.SIG_IGN)
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False)
    assert r.stdout.split() == ["True", "('_terminate',", "True)", "True"], r.stderr[-500:]

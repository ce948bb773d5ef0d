"""kbt evolve end to end with the real simulator: outputs, workers, kills and resume, a real Dask cluster.

A small world (3 x 3 robots, 40 s, a small nest) keeps each run to seconds
while fitness stays informative.  Every run is a real `python -m kbt`
subprocess, so signals are real signals.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kbt.parse import parse_tree

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
SMALL_WORLD = """\
test_length = 40.0
nest_radius = 0.06
food_radius = 0.1
grid_cols = 3
grid_rows = 3
grid_spacing = 0.04
fitness_distance = 0.04
"""
TIMING = ("wall_time", "elapsed")


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("world") / "small.toml"
    path.write_text(SMALL_WORLD)
    return path


def _args(world: Path, out: Path, generations: int = 6) -> list[str]:
    return ["evolve", "-o", str(out), "--world", str(world), "--generations", str(generations),
            "--population", "10", "--lineages", "2", "--final-runs", "20", "--seed", "3"]


def kbt(*args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "kbt", *args], capture_output=True, text=True,
                          env=ENV, timeout=timeout, check=False)
    if check and proc.returncode != 0:
        raise AssertionError(f"kbt {' '.join(args)} exited {proc.returncode}:\n{proc.stderr}")
    return proc


def state(run: Path) -> dict:
    """Everything a run computed, without its timings and its command line (which names its -o)."""
    ckpt = json.loads((run / "checkpoint.json").read_text())
    assert f"--output {run}" in ckpt["config"]["command"]
    del ckpt["config"]["command"]
    for lin in ckpt["lineages"]:
        for row in lin["history"]:
            for k in TIMING:
                del row[k]
    del ckpt["elapsed"]
    files = {name: (run / name).read_text() for name in ("best.bt", "final.json", "hall_of_fame.json")}
    files["best.bt"] = "".join(line for line in files["best.bt"].splitlines(True)
                               if not line.startswith("# command: "))
    return {"checkpoint": ckpt, **files}


@pytest.fixture(scope="module")
def reference(world, tmp_path_factory) -> tuple[Path, dict, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("ref") / "run"
    proc = kbt(*_args(world, out), "--json")
    return out, state(out), proc


def test_run_writes_every_output(reference):
    out, st, proc = reference
    assert "Warning" not in proc.stderr
    summary = json.loads(proc.stdout)
    ckpt = st["checkpoint"]
    assert ckpt["generation"] == 5 and len(ckpt["lineages"]) == 2
    best = max((p for lin in ckpt["lineages"] for p in lin["population"]), key=lambda p: p["fitness"])
    assert summary["best"]["fitness"] == best["fitness"] > 0
    header = [line for line in (out / "best.bt").read_text().splitlines() if line.startswith("#")]
    assert any(line.startswith("# fitness ") for line in header)
    assert any("re-evaluated:" in line and "over 20 simulations" in line for line in header)
    assert any(line.startswith("# seed 3") for line in header)
    assert any(line.startswith("# command: kbt evolve --output") and "--seed 3" in line for line in header)
    assert parse_tree(st["best.bt"]) == parse_tree(best["tree"])
    parse_tree((out / "best.simplified.bt").read_text())
    final = json.loads(st["final.json"])
    assert final["tree"] == best["tree"] and len(final["fitness"]) == 20
    assert summary["final"]["mean"] == final["mean"]
    rows = (out / "history.csv").read_text().splitlines()
    assert rows[0].startswith("lineage,generation,max,mean,median,min,nodes_mean")
    assert len(rows) == 1 + 6 * 2
    hof = json.loads(st["hall_of_fame.json"])
    assert hof[0]["fitness"] == best["fitness"] and all(parse_tree(h["tree"]) for h in hof)


def test_evolve_fitness_is_the_simulators(reference, world):
    """An independent oracle for evolve's fitness: every individual's fitness in
    the checkpoint is `kbt.sim.evaluate` of its tree in the same world with the
    evaluation seed of its lineage and birth generation (README: "Seeds and
    determinism"), and final.json's runs are `kbt.sim.simulate`'s."""
    from kbt.evolve.run import EVAL, seed_for
    from kbt.sim import World, evaluate, simulate

    _, st, _ = reference
    w = World.load(world)
    ckpt = st["checkpoint"]
    sims = ckpt["config"]["world"].get("runs", w.runs)
    assert sims == w.runs == 10
    checked = 0
    for lin in ckpt["lineages"]:
        for ind in {p["tree"]: p for p in lin["population"]}.values():
            seed = seed_for(3, EVAL, lin["index"], ind["born"])
            assert ind["fitness"] == evaluate(parse_tree(ind["tree"]), w, seed, range(sims)), ind
            checked += 1
    assert checked >= 8 and any(p["fitness"] > 0 for lin in ckpt["lineages"] for p in lin["population"])
    final = json.loads(st["final.json"])
    runs = simulate(parse_tree(final["tree"]), w, final["seed"], range(final["runs"]))
    assert final["fitness"] == [r.fitness for r in runs] and final["runs"] == 20


def test_two_workers_give_the_same_run(reference, world, tmp_path):
    kbt(*_args(world, tmp_path / "w2"), "--workers", "2", "-q")
    assert state(tmp_path / "w2") == reference[1]


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "kbt", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def _wait_for_generation(run: Path, generation: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        try:
            if json.loads((run / "checkpoint.json").read_text())["generation"] >= generation:
                return
        except (FileNotFoundError, json.JSONDecodeError):
            pass
        time.sleep(0.02)
    raise AssertionError(f"no checkpoint of generation {generation} within {timeout} s")


@pytest.mark.parametrize("sig, code, extra", [
    (signal.SIGKILL, -signal.SIGKILL, []),
    (signal.SIGTERM, 143, ["--workers", "2"]),
    (signal.SIGINT, 130, []),
])
def test_killed_and_resumed_run_equals_the_uninterrupted_one(reference, world, tmp_path, sig, code, extra):
    run = tmp_path / "cut"
    proc = _start(_args(world, run) + extra)
    _wait_for_generation(run, 2, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    if sig != signal.SIGKILL:
        assert "interrupted after generation" in err and f"kbt evolve --resume {run}" in err
    saved = json.loads((run / "checkpoint.json").read_text())
    assert 2 <= saved["generation"] < 5  # the last complete generation, then nothing half-done
    for name in ("best.bt", "history.csv", "checkpoint.json"):
        assert not list(run.glob(f".{name}.*.tmp")), "an atomic write left its temporary file"
    resumed = kbt("evolve", "--resume", str(run), *extra)
    assert "resuming at generation" in resumed.stderr
    assert state(run) == reference[1]


@pytest.mark.parametrize("args, message", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "choose one"),
    (["--scheduler-timeout", "0"], "--scheduler-timeout"),
    (["--generations", "0"], "--generations"),
    (["--elite", "10", "--population", "10"], "leaves no offspring"),
    (["--world", "missing.toml"], "missing.toml: no such file"),
    (["--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", "1"], "cannot connect to a Dask scheduler"),
])
def test_bad_options_are_one_line_errors(tmp_path, args, message):
    proc = kbt("evolve", "-o", str(tmp_path / "x"), "-q", *args, check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_resume_errors(reference, tmp_path):
    out = reference[0]
    proc = kbt("evolve", "--resume", str(out), "--generations", "9", "--seed", "1", check=False)
    assert proc.returncode == 2 and "drop --generations, --seed" in proc.stderr
    proc = kbt("evolve", "-o", str(out), check=False)
    assert proc.returncode == 2 and f"--resume {out}" in proc.stderr
    proc = kbt("evolve", "--resume", str(tmp_path), check=False)
    assert proc.returncode == 2 and "nothing to resume" in proc.stderr


def test_help_documents_exit_codes():
    out = kbt("evolve", "--help").stdout
    assert "130" in out and "143" in out and "--resume" in out and "--scheduler" in out


# ---------------------------------------------------------------------- Dask


def _scheduler_address(logs: Path, scheduler: subprocess.Popen) -> str:
    """The address the scheduler chose (its --port 0), read from its --scheduler-file.

    The kernel picks the port as the scheduler binds it, so no other process (a
    parallel test worker's cluster) can take it in between, as it could a port
    probed free beforehand."""
    end = time.monotonic() + 60
    while time.monotonic() < end:
        assert scheduler.poll() is None, (logs / "scheduler.log").read_text()
        with contextlib.suppress(FileNotFoundError, json.JSONDecodeError, KeyError):  # not yet (fully) written
            return json.loads((logs / "scheduler.json").read_text())["address"]
        time.sleep(0.1)
    raise AssertionError("the Dask scheduler did not start")


@contextlib.contextmanager
def _cluster(logs: Path, workers: int, env: dict):
    """A real Dask cluster on 127.0.0.1: a scheduler and single-thread workers without nannies."""
    logs.mkdir()
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, *args: str) -> None:
        with open(logs / f"{name}.log", "w") as log:
            procs[name] = subprocess.Popen(["dask", *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                                           cwd=logs)

    try:  # (whatever was started is stopped, also when the cluster fails to come up)
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(logs / "scheduler.json"))
        address = _scheduler_address(logs, procs["scheduler"])
        assert address.startswith("tcp://127.0.0.1:"), address
        for i in range(1, workers + 1):
            start(f"worker{i}", "worker", address, "--name", f"worker{i}", "--nthreads", "1", "--no-nanny",
                  "--no-dashboard", "--local-directory", str(logs))
        end = time.monotonic() + 60
        while (logs / "scheduler.log").read_text().count("Register worker") < workers:
            assert time.monotonic() < end, "the Dask workers did not join"
            time.sleep(0.1)
        yield address, procs, logs
    finally:
        # Workers first, so none waits to reconnect to a scheduler that is gone.
        for name in sorted(procs, key=lambda n: n == "scheduler"):
            p = procs[name]
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.fixture
def cluster(tmp_path):
    with _cluster(tmp_path / "dask", 2, ENV) as c:
        yield c


def _kill_when_busy(address: str, name: str, worker: subprocess.Popen) -> None:
    """SIGKILL the worker called `name` while the scheduler has a task running on it."""
    from distributed import Client

    with Client(address, timeout=20, set_as_default=False) as client:
        addr = next(a for a, w in client.scheduler_info(n_workers=-1)["workers"].items() if w["name"] == name)
        end = time.monotonic() + 60
        while not client.processing([addr])[addr]:
            assert time.monotonic() < end, "the worker never got a task"
            time.sleep(0.01)
        worker.kill()


def test_dask_cluster_gives_the_same_run_and_survives_a_killed_worker(reference, world, tmp_path, cluster):
    address, procs, logs = cluster
    run = tmp_path / "dask"
    proc = _start(_args(world, run, generations=6) + ["--scheduler", address])
    _wait_for_generation(run, 1, proc)
    _kill_when_busy(address, "worker1", procs["worker1"])
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "Warning" not in err
    log = (logs / "scheduler.log").read_text()
    assert "Remove worker" in log
    assert state(run) == reference[1]


def test_a_cluster_without_kbt_is_a_clear_error(world, tmp_path):
    # The cluster's Python must not find kbt, even where kbt is installed (as in CI): a package
    # first on its path that fails to import the way an absent one does.
    shadow = tmp_path / "shadow" / "kbt"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text('raise ModuleNotFoundError("No module named \'kbt\'", name="kbt")\n')
    bare = {**ENV, "PYTHONPATH": str(shadow.parent)}
    bare["PYTHONSAFEPATH"] = "1"  # the cluster's working directory must not be on sys.path either
    with _cluster(tmp_path / "dask", 1, bare) as (address, _, _):
        proc = kbt("evolve", "-o", str(tmp_path / "run"), "--world", str(world), "--generations", "2",
                   "--population", "4", "--final-runs", "0", "--scheduler", address, "-q", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "cannot import 'kbt'; install kbt where they run" in proc.stderr

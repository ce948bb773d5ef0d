"""kbt sim on the command line: table, JSON, trails, record, workers, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from kbt.cli import main
from kbt.sim.record import COLUMNS, FORMAT


def run(*args: str, input: str | None = None):
    return CliRunner().invoke(main, ["sim", *args], input=input)


@pytest.fixture(scope="module")
def short_world(tmp_path_factory):
    p = tmp_path_factory.mktemp("world") / "short.toml"
    p.write_text("test_length = 30\n")
    return str(p)


def test_table(short_world):
    r = run("trees/forward.bt", "--runs", "10", "--world", short_world)
    assert r.exit_code == 0, r.output
    for word in ("fitness", "food", "pickups", "mean", "median", "q1", "q3", "min", "max", "10 runs"):
        assert word in r.stdout


def test_json_matches_the_library(short_world):
    from kbt.io import read_tree
    from kbt.sim import World, simulate

    r = run("trees/paper_fig5.bt", "--runs", "12", "--seed", "3", "--world", short_world, "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    res = simulate(read_tree("trees/paper_fig5.bt"), World.load(short_world), 3, range(12))
    assert [d["food"] for d in data["per_run"]] == [x.food for x in res]
    assert data["fitness"]["mean"] == pytest.approx(np.mean([x.fitness for x in res]))
    assert data["food"]["total"] == sum(x.food for x in res)
    assert set(data) >= {"tree", "runs", "seed", "k", "food_max", "fitness", "food", "pickups", "per_run"}


def test_stdin_tree(short_world):
    r = run("-", "--runs", "1", "--world", short_world, "--json", input="mf()\n")
    assert r.exit_code == 0 and json.loads(r.stdout)["tree"] == "<stdin>"


def test_workers_give_identical_numbers(short_world):
    base = ["trees/paper_fig5.bt", "--runs", "20", "--world", short_world, "--json"]
    one = subprocess.run([sys.executable, "-m", "kbt", "sim", *base], capture_output=True, text=True, check=True)
    two = subprocess.run([sys.executable, "-m", "kbt", "sim", *base, "--workers", "2"], capture_output=True,
                         text=True, check=True)
    assert json.loads(one.stdout) == json.loads(two.stdout)


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".svg", b"<?xml")])
def test_trails(tmp_path, suffix, magic):
    """The figure draws run 0's paths: one segment per robot per control step,
    coloured by carrying exactly as the recorded trajectory says, and its title
    names run 0's result (checked against kbt.sim.simulate)."""
    from kbt.io import read_tree
    from kbt.sim import World, simulate
    from kbt.sim.trails import CARRYING, SEARCHING

    world = tmp_path / "minute.toml"
    world.write_text("test_length = 60\n")
    out = tmp_path / f"trails{suffix}"
    r = run("trees/paper_fig5.bt", "--runs", "1", "--world", str(world), "--trails", str(out))
    assert r.exit_code == 0, r.output
    data = out.read_bytes()
    assert data.startswith(magic) and out.stat().st_size > 10_000
    (res,) = simulate(read_tree("trees/paper_fig5.bt"), World(test_length=60.0), 0, [0], record=True)
    carrying = int((res.trajectory.carrying[1:] != 0).sum())
    searching = res.trajectory.carrying[1:].size - carrying
    assert carrying > 100 and searching > 100  # both colours have something to show
    if suffix == ".svg":
        svg = data.decode()
        # every segment, plus the legend's sample line
        assert svg.count(f"stroke: {CARRYING}") == carrying + 1
        assert svg.count(f"stroke: {SEARCHING}") == searching + 1
        assert f"run 0: {res.food} items collected, fitness {res.fitness:.4f}" in svg
    else:
        import dataclasses
        import io

        import matplotlib.image

        from kbt.sim.trails import draw_trails

        assert data == draw_trails(res, World(test_length=60.0), "png")  # run 0 of that simulation

        def pixels(result, colour: str) -> int:
            px = (matplotlib.image.imread(io.BytesIO(draw_trails(result, World(test_length=60.0), "png")))
                  [:, :, :3] * 255).round().astype(int)
            rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
            return int((np.abs(px - rgb).sum(axis=2) < 30).sum())

        never = dataclasses.replace(res, trajectory=dataclasses.replace(
            res.trajectory, carrying=np.zeros_like(res.trajectory.carrying)))
        # Carrying paths are drawn in their colour: without them only the legend's sample is left.
        assert pixels(res, CARRYING) > pixels(never, CARRYING) + 30
        assert pixels(never, SEARCHING) > pixels(res, SEARCHING) + 30


def test_record(tmp_path, short_world):
    out = tmp_path / "rec.npz"
    r = run("trees/paper_fig5.bt", "--runs", "3", "--world", short_world, "--record", str(out), "--json")
    assert r.exit_code == 0, r.output
    with np.load(out) as npz:
        d = {k: npz[k] for k in npz.files}
        assert str(d["format"]) == FORMAT and "selm3" in str(d["tree"])
        n = 3 * 60 * 25  # runs x ticks (30 s at 2 Hz) x robots
        assert all(d[c].shape == (n,) for c in COLUMNS)
        assert list(np.unique(d["run"])) == [0, 1, 2]
        assert set(np.unique(d["motor"])) <= {0, 1, 2, 3} and set(np.unique(d["carrying"])) <= {0, 1}
        assert np.all(np.abs(d["x"]) < 1.5) and np.all(np.abs(d["y"]) < 1.0)
        per_run = json.loads(r.stdout)["per_run"]
        assert list(d["summary_food"]) == [p["food"] for p in per_run]
        first = (d["run"] == 0) & (d["robot"] == 0)
        assert np.all(np.diff(d["time"][first]) == pytest.approx(0.5))


@pytest.mark.parametrize("args, message", [
    (["missing.bt"], "missing.bt: no such file"),
    (["-"], "<stdin>:1:4:"),
    (["trees/forward.bt", "--world", "nowhere.toml"], "nowhere.toml: no such file"),
    (["trees/forward.bt", "--trails", "x.pdf"], "trails are drawn as .png or .svg"),
    (["trees/forward.bt", "--record", "/no/such/dir/r.npz"], "no such folder"),
    (["trees/forward.bt", "--runs", "0"], "Invalid value for '--runs'"),
    (["trees/forward.bt", "--seed", "-1"], "Invalid value for '--seed'"),
])
def test_bad_input_exits_2_without_traceback(args, message):
    r = run(*args, input="mf(\n")
    assert r.exit_code == 2
    assert message in r.output
    assert "Traceback" not in r.output


def test_bad_world_names_the_parameter(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("message_rangee = 0.1\n")
    r = run("trees/forward.bt", "--world", str(p))
    assert r.exit_code == 2 and "unknown world parameter 'message_rangee'" in r.output

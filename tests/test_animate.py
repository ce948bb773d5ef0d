"""kbt sim --animate: frame count, size, on-screen counts, formats."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from kbt.animate import CARRYING, SEARCHING, animation_bytes, deliveries, frames, timing
from kbt.errors import UsageError
from kbt.parse import parse_tree
from kbt.sim import World, simulate

ROOT = Path(__file__).resolve().parent.parent
WORLD = World(test_length=20.0)  # 40 control steps


@pytest.fixture(scope="module")
def run0():
    tree = parse_tree((ROOT / "trees" / "paper_fig5.bt").read_text())
    (res,) = simulate(tree, WORLD, 0, [0], record=True)
    return res


def test_gif_has_a_frame_per_control_step_and_bounded_size(run0):
    data = animation_bytes(run0, WORLD, "gif")
    with Image.open(io.BytesIO(data)) as im:
        assert im.n_frames == run0.trajectory.x.shape[0] == 40
        assert im.size == (602, 428)
        assert im.info["duration"] == 100  # 10 fps
    assert len(data) < 40 * 20_000


def test_speed_skips_control_steps(run0):
    data = animation_bytes(run0, WORLD, "gif", fps=10, speed=20)  # 2 s a frame: every 4th step
    assert Image.open(io.BytesIO(data)).n_frames == 10
    assert timing(0.5, 10, None).stride == 1
    with pytest.raises(UsageError, match="slowest is --speed 5"):
        timing(0.5, 10, 2)


def test_mp4_frame_count(run0):
    av = pytest.importorskip("av")
    data = animation_bytes(run0, WORLD, "mp4", fps=20)
    with av.open(io.BytesIO(data)) as c:
        assert sum(1 for _ in c.decode(video=0)) == 40


def test_frames_draw_robots_coloured_by_carrying_and_food_count():
    # A hand-made trajectory: robot 0 searching at the left, robot 1 carrying at the right.
    class T:
        time = np.array([[0.0, 0.1], [0.5, 0.6]])
        x = np.array([[-1.0, 1.0], [-1.0, 1.0]])
        y = np.zeros((2, 2))
        heading = np.zeros((2, 2))
        carrying = np.array([[0, 1], [0, 0]])
    imgs = list(frames(T, World(), 1))
    assert len(imgs) == 2
    px = imgs[0].load()
    # arena x = -1 m is 100 px from the left wall at 200 px/m; y = 0 is the arena's middle row
    assert px[101 - 2, 26 + 1 + 200 - 2] == SEARCHING  # off the heading line (to the right)
    assert px[501 - 2, 26 + 1 + 200 - 2] == CARRYING
    assert deliveries(T.carrying).tolist() == [0, 1]


def test_deliveries_are_the_runs_food(run0):
    assert deliveries(run0.trajectory.carrying)[-1] == run0.food


def test_cli_animate(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text("test_length = 10.0\n")
    out = tmp_path / "a.gif"
    tree = str(ROOT / "trees" / "random_walk.bt")
    r = subprocess.run([sys.executable, "-m", "kbt", "sim", tree, "--runs", "1", "--world", str(world),
                        "--animate", str(out), "--json"], capture_output=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    with Image.open(out) as im:
        assert im.n_frames == 20
    r = subprocess.run([sys.executable, "-m", "kbt", "sim", tree, "--runs", "1", "--animate", str(tmp_path / "a.avi")],
                       capture_output=True, timeout=120, check=False)
    assert r.returncode == 2 and b".gif or .mp4" in r.stderr

"""`kbt sim --animate`: a recorded run as a GIF or MP4.

Each frame is drawn with Pillow at a fixed size (so the file size is bounded
by the frame count): the walled arena, the nest and the food region, every
robot as a disc with a line for its heading, blue while searching and orange
while carrying food, and the time and the food delivered so far.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import UsageError

FORMATS = {".gif": "gif", ".mp4": "mp4"}
SEARCHING, CARRYING = (59, 111, 182), (224, 102, 42)
FLOOR, FOOD_FLOOR, NEST, WALL, TEXT = (243, 236, 200), (255, 255, 255), (207, 227, 243), (0, 0, 0), (30, 30, 30)
MAX_FRAMES = 3000  # with the frame size below, bounds a GIF to some tens of MB at worst
BAR = 26  # px of text above the arena


def animation_format(path: str | Path) -> str:
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise UsageError(f"{path}: animations are written as .gif or .mp4, not '{Path(path).suffix or 'no suffix'}'")
    return fmt


@dataclass(frozen=True)
class Timing:
    stride: int  # control steps per frame
    fps: float


def timing(control_period: float, fps: float, speed: float | None) -> Timing:
    """Frames every `stride` control steps so the video runs `speed` x real time at `fps`.

    The default speed shows every control step: fps x control_period.
    """
    if speed is None:
        return Timing(1, fps)
    stride = speed / (fps * control_period)
    if stride < 0.999:
        raise UsageError(f"--speed {speed:g} at --fps {fps:g} needs more than one frame per control step "
                         f"({control_period:g} s); the slowest is --speed {fps * control_period:g}")
    return Timing(max(1, round(stride)), fps)


def deliveries(carrying: np.ndarray) -> np.ndarray:
    """Food delivered up to and including each tick: carrying drops 1 -> 0 only in the nest."""
    c = np.asarray(carrying) != 0
    drops = np.zeros(c.shape[0], dtype=np.int64)
    drops[1:] = (c[:-1] & ~c[1:]).sum(axis=1)
    return np.cumsum(drops)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def frames(traj, world, stride: int = 1, width: int = 600) -> Iterator[object]:
    """PIL images of the run, one per `stride` control steps."""
    from PIL import Image, ImageDraw

    scale = width / world.arena_width
    height = round(world.arena_height * scale)
    size = (width + 2, height + BAR + 2)

    def px(x, y):
        return 1 + (x + world.arena_width / 2) * scale, BAR + 1 + (world.arena_height / 2 - y) * scale

    background = Image.new("RGB", size, (255, 255, 255))
    d = ImageDraw.Draw(background)
    d.rectangle([px(-world.arena_width / 2, world.arena_height / 2), px(world.arena_width / 2, -world.arena_height / 2)],
                fill=FLOOR, outline=WALL, width=2)
    for radius, fill in ((world.food_radius, FOOD_FLOOR), (world.nest_radius, NEST)):
        (x0, y0), (x1, y1) = px(-radius, radius), px(radius, -radius)
        d.ellipse([x0, y0, x1, y1], fill=fill, outline=(150, 140, 100))
    d.text(px(world.nest_radius * 0.2, -world.nest_radius * 0.55), "nest", fill=(90, 120, 150), font=_font(11))
    d.text(px(world.food_radius * 0.72, -world.food_radius * 0.72), "food beyond", fill=(140, 130, 90),
           font=_font(11))
    font = _font(15)
    r = max(world.robot_radius * scale, 4.0)
    food = deliveries(traj.carrying)
    ticks, robots = traj.x.shape
    for t in range(0, ticks, stride):
        img = background.copy()
        d = ImageDraw.Draw(img)
        for k in range(robots):
            cx, cy = px(float(traj.x[t, k]), float(traj.y[t, k]))
            colour = CARRYING if traj.carrying[t, k] else SEARCHING
            d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=colour, outline=(20, 20, 20))
            a = float(traj.heading[t, k])
            d.line([cx, cy, cx + 1.6 * r * math.cos(a), cy - 1.6 * r * math.sin(a)], fill=(0, 0, 0), width=2)
        now = float(np.max(traj.time[t]))
        d.text((8, 5), f"t = {now:6.1f} s", fill=TEXT, font=font)
        d.text((150, 5), f"food delivered: {int(food[t])}", fill=TEXT, font=font)
        carrying = int(np.count_nonzero(traj.carrying[t]))
        d.text((350, 5), f"searching {robots - carrying}", fill=SEARCHING, font=font)
        d.text((470, 5), f"carrying {carrying}", fill=CARRYING, font=font)
        yield img


def frame_count(ticks: int, stride: int) -> int:
    return -(-ticks // stride)


def animation_bytes(result, world, fmt: str, fps: float = 10.0, speed: float | None = None,
                    width: int = 600) -> bytes:
    """The run as GIF or MP4 bytes; `result` must come from a recorded run."""
    traj = result.trajectory
    if traj is None:
        raise ValueError("animation needs a run simulated with record=True")
    tm = timing(world.tick_steps * world.dt, fps, speed)
    n = frame_count(traj.x.shape[0], tm.stride)
    if n > MAX_FRAMES:
        raise UsageError(f"{n} frames: more than {MAX_FRAMES}; raise --speed to skip control steps")
    images = frames(traj, world, tm.stride, width)
    out = io.BytesIO()
    if fmt == "gif":
        first = next(images)
        palette = first.quantize(colors=32)
        rest = [im.quantize(palette=palette, dither=0) for im in images]
        palette.save(out, format="GIF", save_all=True, append_images=rest, duration=round(1000 / tm.fps),
                     loop=0, optimize=False, disposal=1)
        return out.getvalue()
    return _mp4(images, tm.fps, out)


def _mp4(images, fps: float, out: io.BytesIO) -> bytes:
    try:
        import av
    except ImportError:
        raise UsageError("writing .mp4 needs PyAV: pip install 'kbt[video]' (or write a .gif)") from None
    from fractions import Fraction

    container = av.open(out, mode="w", format="mp4")
    stream = None
    for im in images:
        if stream is None:
            stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
            w, h = im.size
            stream.width, stream.height = w - w % 2, h - h % 2
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": "28"}
        frame = av.VideoFrame.from_image(im.crop((0, 0, stream.width, stream.height)))
        for packet in stream.encode(frame):
            container.mux(packet)
    if stream is not None:
        for packet in stream.encode():
            container.mux(packet)
    container.close()
    return out.getvalue()

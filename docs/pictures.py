"""Make the README's pictures: a `kbt trace` tick as a terminal screenshot, and a frame of `kbt sim --animate`.

    PYTHONPATH=. python docs/pictures.py

Writes docs/trace.png and docs/animate_frame.png (small PNGs).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib
from PIL import Image, ImageDraw, ImageFont
from rich.console import Console
from rich.terminal_theme import MONOKAI

from kbt.animate import frames
from kbt.cli.trace import _tick_view
from kbt.parse import parse_tree
from kbt.sim import World, simulate
from kbt.trace import read_inputs_csv, seeded_draw, trace_inputs

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FONTS = Path(matplotlib.__file__).parent / "mpl-data" / "fonts" / "ttf"


def terminal_png(renderable, path: Path, width: int = 100) -> None:
    console = Console(record=True, width=width, file=io.StringIO(), color_system="truecolor", force_terminal=True)
    console.print(renderable)
    lines = console._record_buffer  # segments with styles, as printed
    regular = ImageFont.truetype(str(FONTS / "DejaVuSansMono.ttf"), 14)
    bold = ImageFont.truetype(str(FONTS / "DejaVuSansMono-Bold.ttf"), 14)
    cw, ch = regular.getlength("M"), 18
    text_lines: list[list] = [[]]
    for seg in lines:
        parts = seg.text.split("\n")
        for j, part in enumerate(parts):
            if j:
                text_lines.append([])
            if part:
                text_lines[-1].append((part, seg.style))
    while text_lines and not text_lines[-1]:
        text_lines.pop()
    img = Image.new("RGB", (int(width * cw) + 20, len(text_lines) * ch + 20), (24, 24, 28))
    d = ImageDraw.Draw(img)
    for row, segs in enumerate(text_lines):
        x = 10.0
        for text, style in segs:
            colour = (220, 220, 220)
            font = regular
            if style is not None:
                if style.color is not None:
                    triplet = style.color.get_truecolor(MONOKAI)
                    colour = (triplet.red, triplet.green, triplet.blue)
                if style.dim:
                    colour = tuple(int(c * 0.55) for c in colour)
                if style.bold:
                    font = bold
            d.text((round(x), 10 + row * ch), text, fill=colour, font=font)
            x += cw * len(text)
    img.save(path, optimize=True)


def main() -> None:
    tree = parse_tree((ROOT / "trees" / "paper_fig5.bt").read_text())
    inputs, labels = read_inputs_csv((ROOT / "docs" / "trace_inputs.csv").read_text(), "trace_inputs.csv")
    recs = list(trace_inputs(tree, inputs, seeded_draw(0), labels))
    terminal_png(_tick_view(tree, recs[1]), HERE / "trace.png")
    world = World()
    (res,) = simulate(tree, world, 0, [0], record=True)
    for i, im in enumerate(frames(res.trajectory, world, 1)):
        if i == 300:
            im.quantize(colors=32).save(HERE / "animate_frame.png", optimize=True)
            break
    for p in ("trace.png", "animate_frame.png"):
        print(p, os.path.getsize(HERE / p), "bytes")


if __name__ == "__main__":
    main()

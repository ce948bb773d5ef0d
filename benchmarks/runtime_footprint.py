"""The C runtime's footprint on the kilobot's ATmega328P (avr-gcc -Os).

Prints, from the compiler's own reports:
  - avr-size of the runtime object (flash = text + data, RAM = data + bss);
  - the -fstack-usage frame of every runtime function, and the stack bound
    of a tick for a tree of depth d:  bt_tick + d x tick_node + the deepest
    leaf's work (tick_leaf, or choose + the draw hook);
  - a minimal firmware (main loop ticking the tree, draw hook, blackboard)
    linked with and without the runtime and a tree, so the difference is
    what the runtime and the tree add to a real program.

    python benchmarks/runtime_footprint.py [--tree trees/paper_fig5.bt]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kbt.compile import c_header
from kbt.io import read_tree
from kbt.resources import resources

RUNTIME = ROOT / "kbt" / "runtime"
AVR = ["avr-gcc", "-std=c99", "-mmcu=atmega328p", "-Os", "-Wall", "-Wextra", "-Werror"]

FIRMWARE = r"""
#include <stdint.h>
#include "bt.h"
#include "bt_tree.h"
static float bb[BT_ENTRIES];
static uint16_t seed = 1;
static float draw(uint16_t node) { seed = (uint16_t)(seed * 25173u + 13849u + node); return (seed >> 8) / 256.0f; }
volatile uint8_t motors, sensor;
int main(void) {
    if (bt_init(bt_tree, sizeof bt_tree) != 0) return 1;
    for (;;) {
        bb[BT_DETECTED_FOOD] = sensor & 1;
        bt_tick(bt_tree, bb, draw);
        motors = (uint8_t)bb[BT_MOTORS];
    }
}
"""
BASELINE = r"""
#include <stdint.h>
volatile uint8_t motors, sensor;
int main(void) { for (;;) { motors = sensor; } }
"""


def avr_size(path: Path) -> tuple[int, int, int]:
    out = subprocess.run(["avr-size", str(path)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[1].split()[:3])
    return text, data, bss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", default=str(ROOT / "trees" / "paper_fig5.bt"))
    args = ap.parse_args()
    tree = read_tree(args.tree)
    version = subprocess.run(["avr-gcc", "-dumpversion"], capture_output=True, text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        obj = tmp / "bt.o"
        subprocess.run([*AVR, "-fstack-usage", "-c", str(RUNTIME / "bt.c"), "-o", str(obj)], check=True)
        frames = {}
        for line in obj.with_suffix(".su").read_text().splitlines():
            where, size, kind = line.split("\t")
            frames[where.rsplit(":", 1)[1]] = (int(size), kind)
        text, data, bss = avr_size(obj)
        print(f"avr-gcc {version} -mmcu=atmega328p -Os")
        print(f"runtime object bt.o: flash {text + data} bytes (text {text}, data {data}), RAM {data + bss} bytes")
        print("stack frames (-fstack-usage, return address included):")
        for name, (size, kind) in frames.items():
            print(f"  {name:<14} {size:>3} bytes  {kind}")
        res = resources(tree)
        per_level = frames["tick_node"][0]
        top = max(frames["tick_leaf"][0], frames["choose"][0])
        bound = frames["bt_tick"][0] + res.depth * per_level + top
        print(f"tree {args.tree}: depth {res.depth}, tr_size {res.tr_size} bytes; model tr_stack {res.tr_stack} bytes")
        print(f"  runtime stack bound: bt_tick {frames['bt_tick'][0]} + {res.depth} x {per_level} + {top} "
              f"(deepest leaf's work; plus the draw hook's own frame and libgcc's float compare) = {bound} bytes")
        (tmp / "bt_tree.h").write_text(c_header(tree, args.tree, force=True))
        (tmp / "fw.c").write_text(FIRMWARE)
        (tmp / "base.c").write_text(BASELINE)
        subprocess.run([*AVR, "-I", str(RUNTIME), "-I", str(tmp), str(tmp / "fw.c"), str(RUNTIME / "bt.c"),
                        "-o", str(tmp / "fw.elf")], check=True)
        subprocess.run([*AVR, str(tmp / "base.c"), "-o", str(tmp / "base.elf")], check=True)
        ft, fd, fb = avr_size(tmp / "fw.elf")
        bt_, bd, bb = avr_size(tmp / "base.elf")
        print(f"minimal firmware: flash {ft + fd} bytes, RAM {fd + fb} bytes; empty-loop baseline: flash "
              f"{bt_ + bd}, RAM {bd + bb}")
        print(f"  runtime + tree + blackboard + soft-float add: flash +{ft + fd - bt_ - bd} bytes, "
              f"RAM +{fd + fb - bd - bb} bytes (tree image {res.tr_size}, blackboard 40)")


if __name__ == "__main__":
    main()

"""The C runtime (kbt/runtime/bt.c) against the reference interpreter, built by real compilers.

The host gcc builds the runtime with tests/c/driver.c once per session; the
driver ticks thousands of random trees over random traces with the probm
draws fed identically, and every tick's motors, written entries, root status
and draw sequence must match kbt.interp bit for bit.  avr-gcc builds it for
the kilobot's ATmega328P to check the stack model against the compiler's own
report.  A missing compiler fails under CI (CI=true) and is skipped elsewhere
with the command that installs it: never a silent pass.
"""

from __future__ import annotations

import math
import os
import platform
import random
import re
import shutil
import struct
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import kbt
from kbt.compile import c_header
from kbt.encode import (
    NO_CHILD,
    STATUS_IDLE,
    ImageError,
    decode,
    encode,
    node_size,
    offsets,
    probm_offsets,
    state,
)
from kbt.interp import Interpreter
from kbt.io import read_tree
from kbt.nodes import (
    ENTRIES,
    MAX_ARITY,
    N_ENTRIES,
    SPEC_BY_NAME,
    WRITABLE,
    Compare,
    Const,
    Decorator,
    Entry,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    f32,
    tag_probms,
    walk,
)
from kbt.parse import parse_tree
from kbt.randtree import random_inputs, random_leaf, random_tree
from kbt.resources import RUNTIME_STACK_PER_LEVEL, STACK_PER_LEVEL

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ROOT / "tests" / "c" / "driver.c"
RUNTIME = Path(kbt.__file__).resolve().parent / "runtime"
TREES = ROOT / "trees"

INSTALL = {
    "gcc": "apt-get install gcc",
    "avr-gcc": "apt-get install gcc-avr avr-libc binutils-avr",
    "avr-size": "apt-get install binutils-avr",
}
WARN = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
# IEEE single precision on the host: SSE arithmetic on x86, rounding on
# assignment everywhere (bt.c relies on no more than that).
X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
HOST = WARN + ["-O2", "-fexcess-precision=standard"] + (["-msse2", "-mfpmath=sse"] if X86 else [])
SANITIZE = WARN + ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
AVR = WARN + ["-mmcu=atmega328p", "-Os"]


def tool(name: str) -> str:
    path = shutil.which(name)
    if path:
        return path
    message = f"{name} not found: install it with `{INSTALL[name]}`"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{message} (CI=true: the C runtime tests may not be skipped)")
    pytest.skip(message)


def build(cc: str, flags: list[str], out: Path, *sources: Path, defines: tuple[str, ...] = ()) -> Path:
    cmd = [cc, *flags, *(f"-D{d}" for d in defines), "-I", str(RUNTIME), *map(str, sources), "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed:\n{done.stderr}")
    return out


@pytest.fixture(scope="session")
def host_driver(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("host") / "driver"
    return build(tool("gcc"), HOST, out, RUNTIME / "bt.c", DRIVER)


@pytest.fixture(scope="session")
def sanitized_driver(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("asan") / "driver"
    return build(tool("gcc"), SANITIZE, out, RUNTIME / "bt.c", DRIVER)


# --------------------------------------------------------------------------
# Cases: a tree (or the tree compiled into the driver), a trace, the draws


@dataclass
class Case:
    tree: Node
    inputs: np.ndarray  # (ticks, 7) float32: entries 3..9
    draws: np.ndarray  # (ticks, keys) float32: the draw of each probm stream per tick
    image: bytes | None  # None: the driver's compiled-in header array


def f32_bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


def make_draws(tree: Node, ticks: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform draws, many of them exactly a probm's cumulative sum or 0 (ties)."""
    probms = [n for n in walk(tree) if isinstance(n, Prob)]
    keys = max((n.tag for n in probms), default=-1) + 1
    out = rng.random((ticks, keys), dtype=np.float32)
    for n in probms:
        acc, ties = np.float32(0.0), [np.float32(0.0)]
        for p in n.probs:
            acc = np.float32(acc + np.float32(p))
            if acc < 1:
                ties.append(acc)
        tie = rng.random(ticks) < 0.4
        out[tie, n.tag] = rng.choice(np.array(ties, dtype=np.float32), int(tie.sum()))
    return out


def make_case(tree: Node, ticks: int, rng: np.random.Generator, image: bytes | None = b"") -> Case:
    return Case(tree, random_inputs(rng, ticks), make_draws(tree, ticks, rng),
                encode(tree) if image == b"" else image)


def case_text(c: Case) -> str:
    lines = ["0 -" if c.image is None else f"{len(c.image)} {c.image.hex()}"]
    offs = probm_offsets(c.tree)
    lines.append(" ".join([str(len(offs))] + [f"{o} {k}" for o, k in offs.items()]))
    lines.append(f"{len(c.inputs)} {c.draws.shape[1]}")
    inputs, draws = c.inputs.view(np.uint32), c.draws.view(np.uint32)
    for t in range(len(c.inputs)):
        lines.append(" ".join(f"{b:08x}" for b in (*inputs[t], *draws[t])))
    return "\n".join(lines)


@dataclass
class Outcome:
    init: int
    init_image: bytes
    ticks: list[tuple]  # (status, motors bits, scratchpad bits, send_signal bits, draw keys)
    image: bytes


def run_driver(driver: Path, cases: list[Case]) -> list[Outcome]:
    text = f"{len(cases)}\n" + "\n".join(case_text(c) for c in cases) + "\n"
    done = subprocess.run([str(driver)], input=text, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    lines = iter(done.stdout.splitlines())
    out = []
    for c in cases:
        _, init, image = next(lines).split()
        keys = probm_offsets(c.tree)
        rows = []
        for _ in range(len(c.inputs)):
            f = next(lines).split()
            drawn = tuple(keys.get(int(o), -1) for o in f[5:])
            assert int(f[4]) == len(drawn)
            rows.append((int(f[0]), int(f[1], 16), int(f[2], 16), int(f[3], 16), drawn))
        tag, final = next(lines).split()
        assert tag == "S"
        out.append(Outcome(int(init), bytes.fromhex(image), rows, bytes.fromhex(final)))
    assert next(lines, None) is None
    return out


def reference(c: Case) -> tuple[list[tuple], list[int]]:
    interp = Interpreter(c.tree)
    bb = [0.0] * N_ENTRIES
    rows = []
    for t in range(len(c.inputs)):
        bb[3:] = c.inputs[t].tolist()
        keys: list[int] = []

        def draw(key: int, t: int = t, keys: list[int] = keys) -> float:
            keys.append(key)
            return float(c.draws[t, key])

        s = interp.tick(bb, draw)
        rows.append((int(s), f32_bits(bb[0]), f32_bits(bb[1]), f32_bits(bb[2]), tuple(keys)))
    return rows, interp.memory


def check_same(cases: list[Case], outcomes: list[Outcome]) -> None:
    for c, got in zip(cases, outcomes):
        where = f"tree {c.tree!r}"
        assert got.init == 0, f"bt_init rejected a kbt image ({got.init - 1}): {where}"
        assert got.init_image == encode(c.tree), f"bt_init's reset differs from a fresh image: {where}"
        rows, memory = reference(c)
        for t, (want, have) in enumerate(zip(rows, got.ticks)):
            assert have == want, f"tick {t}: C {have} != reference {want}: {where}"
        assert state(got.image) == memory, f"node memory after the trace: {where}"
        if rows:
            assert got.image[1] == rows[-1][0], "the root's status byte is its last status"


# --------------------------------------------------------------------------
# Trees beyond what random_tree makes: every arity to 63, deep chains


def wide_tree(rng: random.Random, n: int) -> Node:
    kids = tuple(random_leaf(rng) for _ in range(n))
    kind = rng.choice((Seq, Sel, Prob))
    if kind is Prob:
        return tag_probms(Prob(tuple(f32(rng.choice((0.0, 0.01, 0.02, 1 / n))) for _ in range(n - 1)), kids))
    return kind(kids)


def deep_tree(rng: random.Random, levels: int) -> Node:
    node = random_leaf(rng)
    for _ in range(levels - 1):
        r = rng.random()
        if r < 0.3:
            node = Repeat(rng.randint(1, 3), node)
        elif r < 0.5:
            node = Decorator(rng.choice((Status.SUCCESS, Status.FAILURE)), node)
        else:
            others = [random_leaf(rng) for _ in range(rng.randint(1, 2))]
            kids = [node, *others]
            rng.shuffle(kids)
            node = rng.choice((Seq, Sel))(tuple(kids))
    return tag_probms(node)


def corpus(seed: int, n: int, ticks: int) -> list[Case]:
    rng, nrng = random.Random(seed), np.random.default_rng(seed)
    cases = []
    for i in range(n):
        tree = random_tree(rng, max_depth=rng.randint(2, 7), max_arity=rng.choice((2, 3, 4, 5, 8)), p_leaf=0.2)
        cases.append(make_case(tree, ticks, nrng))
    return cases


# --------------------------------------------------------------------------
# Host: the differential test


def test_runtime_matches_reference_on_random_trees(host_driver):
    cases = corpus(seed=6, n=3000, ticks=40)
    check_same(cases, run_driver(host_driver, cases))


def test_runtime_matches_reference_on_wide_and_deep_trees(host_driver):
    rng, nrng = random.Random(7), np.random.default_rng(7)
    trees = [wide_tree(rng, n) for n in range(2, MAX_ARITY + 1) for _ in range(3)]
    trees += [deep_tree(rng, levels) for levels in (30, 31, 60, 150) for _ in range(5)]
    cases = [make_case(t, 60, nrng) for t in trees]
    check_same(cases, run_driver(host_driver, cases))


def test_runtime_ties_and_probm_edges(host_driver):
    """Hand-made ties: entry == constant, draws equal to a cumulative sum, sums past 1."""
    nrng = np.random.default_rng(8)
    pool = [0.0, -0.0, 0.5, -0.05853, 1.0, 1e-38, 1.4e-45, 3.4e38]
    trees = []
    for v in pool:
        for op in ("lt", "ge"):
            trees.append(Seq((Compare(op, Entry(8), Const(f32(v))), Move(3))))
            trees.append(Seq((Compare(op, Const(f32(v)), Entry(9)), Set(1, f32(v)), Compare(op, Entry(1), Entry(9)))))
    trees.append(tag_probms(Prob((0.5, 0.5, 0.5), (Move(3), Move(1), Move(2), Set(2, 1.0)))))
    trees.append(tag_probms(Prob((1.5,), (Move(3), Move(1)))))
    trees.append(tag_probms(Prob((0.0, 0.0), (Move(3), Move(1), Move(2)))))
    trees.append(tag_probms(Prob((f32(0.1),) * 9, tuple(Set(1, f32(i / 10)) for i in range(10)))))
    cases = []
    for t in trees:
        c = make_case(t, 50, nrng)
        # inputs equal to the constants as often as not
        c.inputs[:, 5:] = nrng.choice(np.array(pool, dtype=np.float32), c.inputs[:, 5:].shape)
        cases.append(c)
    check_same(cases, run_driver(host_driver, cases))


def test_bt_init_accepts_exactly_what_decode_accepts(sanitized_driver):
    """Corrupted images: bt_init and kbt.encode.decode agree on which are trees,
    and under AddressSanitizer nothing reads or writes past an image."""
    rng, nrng = random.Random(9), np.random.default_rng(9)
    cases, verdicts = [], []
    codes = [s.code for s in SPEC_BY_NAME.values()] + [0x00, 0x13, 0x17, 0x18, 0x3f, 0x41, 0x7f, 0xff]
    for _ in range(1500):
        tree = random_tree(rng, max_depth=rng.randint(1, 5), max_arity=4)
        image = bytearray(encode(tree))
        for _ in range(rng.choice((1, 1, 2))):
            at = rng.randrange(len(image))
            r = rng.random()
            image[at] = (rng.randrange(256) if r < 0.4 else rng.choice(codes) | rng.choice((0, 2, 3))
                         if r < 0.7 else (image[at] + rng.choice((-2, -1, 1, 2))) % 256)
        image = bytes(image)
        try:
            verdicts.append(decode(image))
        except ImageError:
            verdicts.append(None)
        # A tree bt_init accepts is ticked too: the sanitizer watches those ticks.
        ticks = 0 if verdicts[-1] is None else 5
        c = make_case(verdicts[-1] or tree, ticks, nrng, image=image)
        cases.append(c)
    outcomes = run_driver(sanitized_driver, cases)
    for c, decoded, got in zip(cases, verdicts, outcomes):
        assert (got.init == 0) == (decoded is not None), f"image {c.image.hex()}: bt_init {got.init}"
        if decoded is not None and not any(
            isinstance(x, float) and math.isnan(x) for n in walk(decoded) for x in _floats(n)
        ):
            assert got.init_image == encode(decoded), "bt_init resets what encode writes fresh"
    assert 100 < sum(v is None for v in verdicts) < len(verdicts) - 100, "both verdicts well represented"


def boundary_images(tree: Node) -> list[tuple[bytes, bool | None]]:
    """The tree's image with each range-checked field set to the values on and
    around its limits, with whether the format allows that value (None: the
    field changes the tiling, so only decode can say).  Random corruption
    almost never lands exactly on a limit (entry index 10, repeat count 0)."""
    image = encode(tree)
    out = []
    for off, node in zip(offsets(tree), walk(tree)):
        fields: list[tuple[int, tuple[int, ...], Callable[[int], bool] | None]] = []
        code = image[off]
        match node:
            case Compare(left=a, right=b):
                size = node_size(image, off)
                entries = (0, 1, N_ENTRIES - 2, N_ENTRIES - 1, N_ENTRIES, N_ENTRIES + 1, 127, 128, 255)
                if isinstance(a, Entry):
                    fields.append((off + 2, entries, lambda v: v < N_ENTRIES))
                if isinstance(b, Entry):
                    fields.append((off + size - 1, entries, lambda v: v < N_ENTRIES))
            case Set():
                fields.append((off + 2, (0, 1, 2, 3, N_ENTRIES - 1, N_ENTRIES, 255), lambda v: v in WRITABLE))
            case Repeat():
                fields.append((off + 2, (0, 1, 2, 254, 255), lambda v: v >= 1))
            case Seq() | Sel() | Prob():
                kind = code & ~MAX_ARITY
                fields.append((off, tuple(kind | k for k in (0, 1, 2, len(node.children) - 1,
                                                              len(node.children) + 1, MAX_ARITY)), None))
        fields.append((off, tuple((code + d) % 256 for d in (-1, 1)), None))
        for at, values, allowed in fields:
            for v in values:
                bad = bytearray(image)
                bad[at] = v
                out.append((bytes(bad), None if allowed is None else allowed(v)))
    return out


def test_bt_init_boundary_fields(sanitized_driver):
    """Every range-checked field of every node at and around its limits: bt_init
    accepts exactly what the format allows (an explicit table, not only decode),
    and under AddressSanitizer ticking what it accepts stays inside the image."""
    rng, nrng = random.Random(14), np.random.default_rng(14)
    trees = [random_tree(rng, max_depth=4, max_arity=3) for _ in range(40)]
    trees.append(parse_tree("seqm2(ifltvar(delta_dist_nest, scratchpad), set(send_signal, 1.0))"))
    trees.append(parse_tree("selm2(ifgecon(delta_dist_nest, 0.5), repeat(255, ifge(0.5, density)))"))
    cases, expected = [], []
    for tree in trees:
        for image, allowed in boundary_images(tree):
            try:
                decoded = decode(image)
            except ImageError:
                decoded = None
            if allowed is not None:
                assert (decoded is not None) == allowed, f"decode of {image.hex()}"
            expected.append(decoded)
            cases.append(make_case(decoded or tree, 0 if decoded is None else 3, nrng, image=image))
    seen = {e is None for e in expected}
    assert seen == {True, False}
    for c, decoded, got in zip(cases, expected, run_driver(sanitized_driver, cases)):
        assert (got.init == 0) == (decoded is not None), f"image {c.image.hex()}: bt_init {got.init}"


def _floats(n: Node) -> list[float]:
    match n:
        case Prob(probs=p):
            return list(p)
        case Set(value=v):
            return [v]
        case Compare(left=a, right=b):
            return [o.value for o in (a, b) if isinstance(o, Const)]
    return []


def test_runtime_under_sanitizers(sanitized_driver):
    """Undefined behaviour or a stray access would abort the sanitized driver."""
    rng, nrng = random.Random(10), np.random.default_rng(10)
    cases = corpus(seed=10, n=300, ticks=30)
    cases += [make_case(wide_tree(rng, MAX_ARITY), 20, nrng), make_case(deep_tree(rng, 120), 20, nrng)]
    check_same(cases, run_driver(sanitized_driver, cases))


# --------------------------------------------------------------------------
# Generated headers compile and run (host) and compile for the kilobot (AVR)


def header_trees() -> list[tuple[str, Node]]:
    rng = random.Random(11)
    mixed = tag_probms(Sel((
        Prob((0.25, 0.5), (Repeat(3, Move(3)), Compare("ge", Const(0.5), Entry(4)), Set(2, 1.0))),
        Seq((Decorator(Status.FAILURE, Compare("lt", Entry(8), Entry(1))), Move(1))),
        Prob((0.75,), (Move(2), random_tree(rng, 3, 3))),
    )))
    return [("trees/paper_fig5.bt", read_tree(str(TREES / "paper_fig5.bt"))),
            ("trees/random_walk.bt", read_tree(str(TREES / "random_walk.bt"))),
            ("mixed */ /* tricky name.bt", mixed)]


def test_generated_headers_compile_and_tick_like_the_reference(tmp_path):
    gcc = tool("gcc")
    nrng = np.random.default_rng(12)
    for i, (source, tree) in enumerate(header_trees()):
        name = f"tree_{i}"
        header = tmp_path / f"{name}.h"
        header.write_text(c_header(tree, source, name=name), encoding="utf-8")
        driver = build(gcc, HOST, tmp_path / f"driver_{i}", RUNTIME / "bt.c", DRIVER,
                       defines=(f'BT_TREE_HEADER="{header}"', f"BT_TREE_NAME={name}"))
        cases = [make_case(tree, 80, nrng, image=None) for _ in range(3)]
        check_same(cases, run_driver(driver, cases))


def test_generated_header_compiles_for_the_kilobot(tmp_path):
    avr = tool("avr-gcc")
    for i, (source, tree) in enumerate(header_trees()):
        header = tmp_path / f"t{i}.h"
        header.write_text(c_header(tree, source), encoding="utf-8")
        build(avr, AVR, tmp_path / f"driver_{i}.elf", RUNTIME / "bt.c", DRIVER,
              defines=(f'BT_TREE_HEADER="{header}"', "BT_TREE_NAME=bt_tree"))


# --------------------------------------------------------------------------
# AVR: the stack one level of recursion really costs, and the footprint


def stack_usage(tmp_path: Path) -> dict[str, tuple[int, str]]:
    avr = tool("avr-gcc")
    obj = tmp_path / "bt.o"
    build(avr, AVR + ["-fstack-usage", "-c"], obj, RUNTIME / "bt.c")
    report = obj.with_suffix(".su").read_text()
    out = {}
    for line in report.splitlines():
        where, size, kind = line.split("\t")
        out[where.rsplit(":", 1)[1].split(".")[0]] = (int(size), kind)
    return out


def test_model_stack_per_level_covers_the_compiled_recursion(tmp_path):
    usage = stack_usage(tmp_path)
    assert "tick_node" in usage, f"no recursive tick_node in the stack report: {usage}"
    per_level, kind = usage["tick_node"]
    assert kind == "static", "tick_node's frame must not depend on run-time values"
    assert all(k == "static" for _, k in usage.values()), usage
    # The frame includes the return address (avr-gcc counts it: a leaf is 2).
    assert per_level <= STACK_PER_LEVEL, (
        f"one level of bt_tick recursion costs {per_level} bytes on the ATmega328P, more than the "
        f"model's {STACK_PER_LEVEL}: raise kbt.resources.STACK_PER_LEVEL")
    version = subprocess.run([tool("avr-gcc"), "-dumpversion"], capture_output=True, text=True,
                             check=True).stdout.strip()
    if version == "5.4.0":  # the compiler RUNTIME_STACK_PER_LEVEL was measured with
        assert per_level == RUNTIME_STACK_PER_LEVEL


def _footprint_program():
    """benchmarks/runtime_footprint.py, whose programs the README's figures come from."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("runtime_footprint", ROOT / "benchmarks" / "runtime_footprint.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _readme_footprint() -> dict[str, tuple[int, int]]:
    text = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(r"the runtime is (\d+) bytes of flash and (\d+) bytes of RAM", text)
    f = re.search(r"\((\d+) bytes\) is (\d+) bytes of flash and (\d+) bytes of RAM, against (\d+) and (\d+) "
                  r"for an empty loop", text)
    assert m and f, "the README's footprint sentence changed: update this test"
    return {"runtime": (int(m[1]), int(m[2])), "tree": (int(f[1]), 0),
            "firmware": (int(f[2]), int(f[3])), "baseline": (int(f[4]), int(f[5]))}


def test_runtime_footprint_on_the_kilobot(tmp_path):
    """The README's figures, exactly, with the compiler they were measured with
    (avr-gcc 5.4.0 -Os); with another compiler only the kilobot's hard limits."""
    fp = _footprint_program()
    stack_usage(tmp_path)  # builds bt.o
    text, data, bss = fp.avr_size(tmp_path / "bt.o")
    runtime = (text + data, data + bss)
    tree = read_tree(str(TREES / "paper_fig5.bt"))
    (tmp_path / "bt_tree.h").write_text(c_header(tree, "trees/paper_fig5.bt", force=True))
    (tmp_path / "fw.c").write_text(fp.FIRMWARE)
    (tmp_path / "base.c").write_text(fp.BASELINE)
    avr = tool("avr-gcc")
    build(avr, fp.AVR[1:], tmp_path / "fw.elf", tmp_path / "fw.c", RUNTIME / "bt.c")  # bt_tree.h: next to fw.c
    build(avr, fp.AVR[1:], tmp_path / "base.elf", tmp_path / "base.c")
    ft, fd, fb = fp.avr_size(tmp_path / "fw.elf")
    bt_, bd, bb = fp.avr_size(tmp_path / "base.elf")
    got = {"runtime": runtime, "tree": (len(encode(tree)), 0), "firmware": (ft + fd, fd + fb),
           "baseline": (bt_ + bd, bd + bb)}
    assert runtime[0] <= 2048 and runtime[1] <= 8, f"runtime flash/RAM {runtime}"
    assert got["firmware"][1] - got["baseline"][1] <= 40 + len(encode(tree)) + 16, got  # blackboard, tree, seed
    version = subprocess.run([avr, "-dumpversion"], capture_output=True, text=True, check=True).stdout.strip()
    if version == "5.4.0":
        assert got == _readme_footprint(), "the footprint moved: update the README (python " \
            "benchmarks/runtime_footprint.py) or find what grew"
    else:
        assert got["tree"] == _readme_footprint()["tree"]


# --------------------------------------------------------------------------
# bt.h and kbt.nodes describe the same format


def test_bt_h_codes_match_the_node_table():
    defines = {m[1]: int(m[2], 0) for m in re.finditer(r"#define (BT_\w+) (0x[0-9A-Fa-f]+|\d+)", (RUNTIME / "bt.h").read_text())}
    for name in ("seqm", "selm", "probm", "repeat", "successd", "failured", "successl", "failurel",
                 "mf", "ml", "mr", "set"):
        assert defines[f"BT_{name.upper()}"] == SPEC_BY_NAME[name].code, name
    assert defines["BT_IFLT"] == SPEC_BY_NAME["ifltvar"].code
    assert defines["BT_IFGE"] == SPEC_BY_NAME["ifgevar"].code
    assert defines["BT_IFLT"] | defines["BT_RIGHT_CONST"] == SPEC_BY_NAME["ifltcon"].code
    assert defines["BT_IFGE"] | defines["BT_LEFT_CONST"] == SPEC_BY_NAME["ifge"].code
    assert (defines["BT_SUCCESS"], defines["BT_FAILURE"], defines["BT_RUNNING"]) == tuple(Status)
    assert defines["BT_IDLE"] == STATUS_IDLE and defines["BT_NO_CHILD"] == NO_CHILD
    assert defines["BT_ENTRIES"] == N_ENTRIES
    for e in ENTRIES:
        assert defines[f"BT_{e.name.upper()}"] == e.index


def test_a_missing_compiler_skips_with_the_install_command_or_fails_under_ci(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="apt-get install gcc-avr avr-libc"):
        tool("avr-gcc")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true"):
        tool("avr-gcc")


def test_runtime_agrees_under_x87_excess_precision(tmp_path):
    """x87 arithmetic keeps 80-bit intermediates, and gnu99's fast excess precision
    does not round them on assignment; bt.c must still agree bit for bit (without
    its volatile probm sum this build disagrees on ties within a thousand trees)."""
    if not X86:
        pytest.skip("x87 floating point exists only on x86")
    flags = [f for f in HOST if f not in ("-std=c99", "-msse2", "-mfpmath=sse", "-fexcess-precision=standard")]
    flags += ["-std=gnu99", "-mfpmath=387", "-fexcess-precision=fast"]
    driver = build(tool("gcc"), flags, tmp_path / "driver_x87", RUNTIME / "bt.c", DRIVER)
    cases = corpus(seed=13, n=1500, ticks=40)
    check_same(cases, run_driver(driver, cases))


@pytest.mark.slow
def test_runtime_matches_reference_on_many_more_trees(host_driver):
    for seed in range(100, 110):
        cases = corpus(seed=seed, n=3000, ticks=60)
        check_same(cases, run_driver(host_driver, cases))

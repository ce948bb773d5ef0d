"""kbt firmware: the generated program against kbt sim's controller model, tick by tick.

The program's host build (the system C compiler, kbt's host kilolib) runs one
robot; kbt.firmware.model.ModelRobot (the semantics of kbt/sim/_kernels.py
restated for one robot) gets the same scripted inputs: the region under the
robot at every kilo_tick (the firmware samples it through its light
classifier: DLP colour-wheel patterns or ambient levels), messages with
their measured distances, and the same probm draws.  After every control
step both must agree on the blackboard, the motors and what the robot sends.
avr-gcc builds the same program for the ATmega328P.  A missing compiler
fails under CI (CI=true) and is skipped elsewhere, naming the package.
"""

from __future__ import annotations

import os
import random
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbt.firmware import Config, program_files
from kbt.firmware.host import Firmware, xorshift_draws
from kbt.firmware.model import FOOD, GAP, NEST, ModelRobot, due
from kbt.io import read_tree
from kbt.parse import parse_tree
from kbt.randtree import random_tree
from kbt.resources import resources

ROOT = Path(__file__).resolve().parent.parent
TREES = ROOT / "trees"
INSTALL = {"cc": "apt-get install gcc", "avr-gcc": "apt-get install gcc-avr avr-libc binutils-avr",
           "make": "apt-get install make"}


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"{tool} missing under CI: {INSTALL[tool]}")
        pytest.skip(f"{tool} not installed: {INSTALL[tool]}")
    return path


_FW: dict = {}


def firmware(tree, config: Config = Config()) -> Firmware:  # noqa: B008
    need("cc")
    key = (str(tree), config)
    if key not in _FW:
        _FW[key] = Firmware(program_files(tree, "test", config), config)
    return _FW[key]


def motor_of(view) -> int:
    return (1 if view.duty_left else 0) | (2 if view.duty_right else 0)


def script(rng: random.Random, n_ticks: int):
    """Per kilo_tick: the region under the robot and the messages arriving before that loop call."""
    n_k = n_ticks * 16 + 2
    regions, region = [], rng.choice((NEST, GAP, FOOD))
    for _ in range(n_k):
        if rng.random() < 0.08:
            region = rng.choice((NEST, GAP, FOOD))
        regions.append(region)
    messages: list[list[tuple]] = [[] for _ in range(n_k)]
    for k in range(n_k):
        if rng.random() < 0.25:
            for _ in range(rng.choice((1, 1, 2, 3))):
                hops_f, hops_n = rng.randint(0, 7), rng.randint(0, 7)
                dist_f = 0 if hops_f == 0 else rng.choice((500, rng.randint(30, 700)))
                dist_n = 0 if hops_n == 0 else rng.choice((500, rng.randint(30, 700)))
                messages[k].append((rng.randint(1, 6), int(rng.random() < 0.2), hops_f, dist_f, hops_n, dist_n,
                                    rng.randint(20, 120)))
    return regions, messages


def payload(uid, sig, hf, df, hn, dn) -> bytes:
    return struct.pack("<HBBHBH", uid, sig, hf, df, hn, dn)


def run_both(tree, config: Config, regions, messages, seed: int = 0, wheel_phase: int | None = None):
    """Drive firmware and model with the script; yield (control step, firmware view, model, message) per step."""
    fw = firmware(tree, config)
    fw.new(1, seed)
    if wheel_phase is not None:
        fw.set_wheel_phase(0, wheel_phase)
    fw.set_region(0, regions[0])
    fw.boot(0, 0)
    model = ModelRobot(tree, regions[0], median_window=config.median_window, smoothing=config.smoothing,
                       hop_limit=config.hop_limit, far=config.far_mm / 1000)
    draw = xorshift_draws(fw.rand_state(0))
    samples = ticks = 0
    for k, region in enumerate(regions):
        fw.set_region(0, region)
        for uid, sig, hf, df, hn, dn, mm in messages[k]:
            fw.rx(0, payload(uid, sig, hf, df, hn, dn), mm)
            model.receive(uid, sig, hf, df / 1000, hn, dn / 1000, mm / 1000)
        fw.loop(0, k)
        if due(samples, k, config.sense_hz):
            samples += 1
            model.sample(region)
        if due(ticks, k, config.control_hz):
            ticks += 1
            model.tick(draw)
            yield ticks, fw.view(0), model, fw.tx(0)


def check_step(step, view, model, msg):
    where = f"control step {step}"
    assert view.n_ticks == step, where
    bb = view.bb
    for i in (0, 1, 2, 3, 4, 5):
        assert bb[i] == model.bb[i], f"{where}: entry {i}: firmware {bb[i]} model {model.bb[i]}"
    for i in (8, 9):  # exact: the firmware's integer sums, the model's float64, both rounded once to float32
        assert bb[i] == model.bb[i], f"{where}: entry {i}: firmware {bb[i]!r} model {model.bb[i]!r}"
    # density in float32 on the robot: a few roundings of 6e-8 relative, and the change
    # of the average inherits the average's absolute error
    assert bb[6] == pytest.approx(model.bb[6], rel=1e-6, abs=1e-9), f"{where}: density"
    assert bb[7] == pytest.approx(model.bb[7], abs=1e-6 * max(1.0, model.bb[6])), f"{where}: delta_density"
    assert view.motor == model.motor == motor_of(view), where
    assert (view.hops_food, view.hops_nest, view.carrying) == (model.hops_f, model.hops_n, model.carry), where
    assert view.dist_food == round(model.dist_f * 1000) and view.dist_nest == round(model.dist_n * 1000), where
    assert (view.deliveries, view.pickups) == (model.deliveries, model.pickups), where
    sig, hf, df, hn, dn = model.message()
    assert msg is not None and msg[:9] == payload(0, sig, hf, round(df * 1000), hn, round(dn * 1000)), where


TREE_TEXTS = [
    "mf()",
    "selm2(seqm2(ifgecon(detected_food, 0.5), ml()), mf())",
    # every sensor entry steers something, send_signal and scratchpad written
    ("seqm4(set(send_signal, 1.0), selm3(seqm2(ifltcon(delta_dist_food, 0.0), mf()), "
     "seqm2(ifgecon(delta_density, 0.0), mr()), seqm2(ifgevar(received_signal, carrying_food), ml())), "
     "set(scratchpad, 0.25), probm2(0.3, successl(), set(send_signal, 0.0)))"),
]


@pytest.mark.parametrize("classifier", ["dlp", "ambient"])
@pytest.mark.parametrize("text", TREE_TEXTS + ["paper_fig5"])
def test_firmware_matches_model_tick_by_tick(text, classifier):
    tree = read_tree(str(TREES / "paper_fig5.bt")) if text == "paper_fig5" else parse_tree(text, "t")
    config = Config(classifier=classifier)
    for seed in range(6):
        rng = random.Random(seed)
        regions, messages = script(rng, 60)
        n = 0
        for step, view, model, msg in run_both(tree, config, regions, messages, seed, rng.randrange(8333)):
            check_step(step, view, model, msg)
            n += 1
        assert n == (len(regions) - 1) * config.control_hz // 31 + 1


def test_random_trees_match_model():
    rng = random.Random(7)
    for i in range(12):
        tree = random_tree(rng, max_depth=5)
        if resources(tree).r_usage > 1:
            continue
        regions, messages = script(rng, 30)
        for step, view, model, msg in run_both(tree, Config(), regions, messages, i):
            check_step(step, view, model, msg)


def test_whole_millimetres_by_design():
    """By design the firmware's distances are whole millimetres (estimate_distance's unit).

    kbt sim's model carries the true centre-to-centre distance in metres; the
    firmware gets it rounded to a millimetre at every hop, and its Δdist
    values are multiples of 1 mm / smoothing window (0.2 mm).  Here one
    neighbour at hop 0 is heard at 37.4 mm: the model's distance to food is
    0.0374 m, the firmware's 37 mm, and Δdist_food differs by 0.4 mm / 5.
    Fig 5's threshold ifltcon(Δdist_nest, -0.058530) therefore reads as
    Δdist_nest <= -0.0586 on the robot.
    """
    tree = parse_tree("mf()", "t")
    fw = firmware(tree, Config())
    fw.new(1, 0)
    fw.set_region(0, GAP)
    fw.boot(0, 0)
    model = ModelRobot(tree, GAP)
    draw = xorshift_draws(fw.rand_state(0))
    fw.loop(0, 0)
    model.sample(GAP)
    model.tick(draw)
    fw.rx(0, payload(1, 0, 0, 0, 7, 500), round(37.4))
    model.receive(1, 0, 0, 0.0, 7, 0.5, 0.0374)
    for k in range(1, 17):  # to the next control step (every sample reads the gap, as the model's prefill)
        fw.loop(0, k)
    model.tick(draw)
    view = fw.view(0)
    assert view.dist_food == 37 and model.dist_f == pytest.approx(0.0374)
    assert view.bb[8] == np.float32((37 - 500) / 5000)
    assert model.bb[8] == np.float32((0.0374 - 0.5) / 5)
    assert abs(view.bb[8] - model.bb[8]) == pytest.approx(0.0004 / 5, rel=1e-3)
    # every Δdist the firmware can produce is a whole number of 0.2 mm
    assert round(view.bb[8] * 5000) == pytest.approx(view.bb[8] * 5000, abs=1e-3)


def test_dlp_classifier_every_wheel_phase():
    """The colour-wheel classifier reads each region's pattern whatever the wheel's phase."""
    tree = parse_tree("mf()", "t")
    fw = firmware(tree, Config())
    for phase in range(0, 8333, 97):
        for region in (NEST, GAP, FOOD):
            fw.new(1, phase)
            fw.set_wheel_phase(0, phase)
            fw.set_region(0, region)
            fw.boot(0, 0)
            fw.loop(0, 0)
            assert fw.view(0).region == region, (phase, region)


def test_motors_spin_up_and_calibrated_duties():
    tree = parse_tree("seqm4(mf(), ml(), mr(), ml())", "t")
    regions = [NEST] * (16 * 9)
    seen = []
    for step, view, model, msg in run_both(tree, Config(), regions, [[] for _ in regions]):
        seen.append((view.motor, view.duty_left, view.duty_right, view.spinups))
    # forward (spin-up), left (left motor keeps running: no spin-up), right (spin-up), left (spin-up)
    assert seen[:5] == [(3, 70, 70, 1), (1, 70, 0, 1), (2, 0, 70, 2), (1, 70, 0, 3), (3, 70, 70, 4)]


def test_message_layout_and_signal():
    tree = parse_tree("seqm2(set(send_signal, 0.75), mf())", "t")
    regions = [FOOD] * 40
    steps = list(run_both(tree, Config(), regions, [[] for _ in regions]))
    _, _, _, msg = steps[1]
    uid, sig, hf, df, hn, dn = struct.unpack("<HBBHBH", msg[:9])
    assert (uid, sig, hf, df, hn, dn) == (0, 1, 0, 0, 7, 500)
    assert msg[9] == 0  # type NORMAL


# --------------------------------------------------------------- the AVR build

def test_avr_build_fig5_fits():
    need("avr-gcc")
    from kbt.firmware.build import avr_size

    tree = read_tree(str(TREES / "paper_fig5.bt"))
    for classifier in ("dlp", "ambient"):
        size = avr_size(program_files(tree, "fig5", Config(classifier=classifier)), resources(tree).tr_size,
                        1024, 500)
        assert size.ok and 4000 < size.flash <= 28 * 1024, size
        assert size.data >= resources(tree).tr_size  # the tree's image lives in RAM
        assert size.ram_budgeted <= 2048


def test_make_check_in_generated_dir(tmp_path):
    need("avr-gcc")
    need("make")
    out = tmp_path / "fw"
    r = subprocess.run([sys.executable, "-m", "kbt", "firmware", str(TREES / "paper_fig5.bt"), "-o", str(out)],
                       check=False, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["make", "check"], check=False, cwd=out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "bytes of flash of 28672" in r.stdout
    r = subprocess.run(["make"], check=False, cwd=out, capture_output=True, text=True)
    assert r.returncode != 0 and "KILOLIB" in r.stderr


def test_make_links_a_kilolib_layout_and_checks_the_flash_limit(tmp_path):
    """`make KILOLIB=DIR` compiles against DIR/kilolib.h and links DIR/build/kilolib.a (here kbt's stand-in
    laid out as kilolib is), writes the .hex, and fails over the flash limit."""
    avr = need("avr-gcc")
    need("make")
    out = tmp_path / "fw"
    r = subprocess.run([sys.executable, "-m", "kbt", "firmware", str(TREES / "paper_fig5.bt"), "-o", str(out),
                        "--no-size"], check=False, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lib = tmp_path / "kilolib"
    (lib / "build").mkdir(parents=True)
    shutil.copy(out / "kbt_kilolib" / "kilolib.h", lib / "kilolib.h")
    subprocess.run([avr, "-mmcu=atmega328p", "-Os", "-I", str(lib), "-c", str(out / "kbt_kilolib" / "kilolib_stub.c"),
                    "-o", str(lib / "stub.o")], check=True)
    subprocess.run([shutil.which("avr-ar") or "avr-ar", "rcs", str(lib / "build" / "kilolib.a"), str(lib / "stub.o")],
                   check=True)
    r = subprocess.run(["make", f"KILOLIB={lib}"], check=False, cwd=out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    hexfile = (out / "controller.hex").read_text()
    assert hexfile.startswith(":") and hexfile.rstrip().endswith(":00000001FF")
    r = subprocess.run(["make", "check", "FLASH_LIMIT=1000"], check=False, cwd=out, capture_output=True, text=True)
    assert r.returncode != 0 and "over the 1000 below the bootloader" in r.stderr


def test_host_world_counts_shape():
    """The C world loop runs the robots and counts food per robot."""
    tree = parse_tree("mf()", "t")
    fw = firmware(tree, Config())
    assert fw.lib.kbt_host_state_bytes() > 0
    fw.new(3, 1)
    d, p = fw.counts()
    assert d.shape == (3,) and not d.any() and not p.any()
    assert np.all(d == 0)

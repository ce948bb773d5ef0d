"""kbt firmware and kbt sim --controller firmware on the command line: outputs, JSON, bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "trees" / "paper_fig5.bt"
FILES = {"Makefile", "bt.c", "bt.h", "bt_tree.h", "controller.c", "kbt_config.h", "kbt_kilolib/kilolib.h",
         "kbt_kilolib/kilolib_stub.c"}


def run(*args, stdin: str | None = None, env: dict | None = None):
    if args[0] != "sim":
        args = ("firmware", *args)
    return subprocess.run([sys.executable, "-m", "kbt", *args], check=False, capture_output=True, text=True,
                          input=stdin, env=(os.environ | env) if env else None)


def listing(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}


def test_writes_the_program_and_reports_json(tmp_path):
    out = tmp_path / "fw"
    res = run(str(FIG5), "-o", str(out), "--json")
    assert res.returncode == 0, res.stderr
    assert listing(out) == FILES
    report = json.loads(res.stdout)
    assert report["files"] == sorted(FILES)
    assert report["resources"]["tr_size"] == 119
    assert report["config"]["classifier"] == "dlp"
    if shutil.which("avr-gcc"):
        avr = report["avr"]
        assert avr["ok"] and avr["flash"] == avr["text"] + avr["data"] and avr["flash_limit"] == 28672
        assert avr["ram"] == avr["data"] + avr["bss"] and avr["ram_budgeted"] == avr["ram"] - 119 + 1024 + 500
    else:
        assert report["avr"] is None and "gcc-avr" in report["avr_error"]
    header = (out / "bt_tree.h").read_text()
    assert "static uint8_t bt_tree[BT_TREE_SIZE]" in header
    assert "#define KBT_CLASSIFIER KBT_CLASSIFIER_DLP" in (out / "kbt_config.h").read_text()


def test_ambient_classifier_flag(tmp_path):
    out = tmp_path / "fw"
    res = run(str(FIG5), "-o", str(out), "--classifier", "ambient", "--ambient-nest-below", "200", "--no-size")
    assert res.returncode == 0, res.stderr
    cfg = (out / "kbt_config.h").read_text()
    assert "#define KBT_CLASSIFIER KBT_CLASSIFIER_AMBIENT" in cfg and "KBT_AMBIENT_NEST_BELOW 200" in cfg


def test_stdin_tree(tmp_path):
    out = tmp_path / "fw"
    res = run("-", "-o", str(out), "--no-size", stdin="mf()\n")
    assert res.returncode == 0, res.stderr
    assert "source:    <stdin>" in (out / "bt_tree.h").read_text()


def test_non_empty_dir_needs_force(tmp_path):
    out = tmp_path / "fw"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    res = run(str(FIG5), "-o", str(out), "--no-size")
    assert res.returncode == 2 and "not empty" in res.stderr and "--force" in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert listing(out) == {"notes.txt"}
    res = run(str(FIG5), "-o", str(out), "--no-size", "--force")
    assert res.returncode == 0, res.stderr
    assert listing(out) == FILES | {"notes.txt"} and (out / "notes.txt").read_text() == "mine"


def test_empty_existing_dir_is_fine(tmp_path):
    out = tmp_path / "fw"
    out.mkdir()
    assert run(str(FIG5), "-o", str(out), "--no-size").returncode == 0
    assert listing(out) == FILES


def test_over_budget_is_refused_and_nothing_written(tmp_path):
    out = tmp_path / "fw"
    res = run(str(FIG5), "-o", str(out), "--tree-budget", "100", "--no-size")
    assert res.returncode == 1
    assert "over the kilobot's budget, no program written" in res.stderr and "--allow-over-budget" in res.stderr
    assert not out.exists() and not list(tmp_path.iterdir())
    res = run(str(FIG5), "-o", str(out), "--tree-budget", "100", "--no-size", "--allow-over-budget")
    assert res.returncode == 0, res.stderr
    assert "over the kilobot's budget" in (out / "bt_tree.h").read_text()


def test_bad_inputs_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.bt"
    bad.write_text("seqm2(mf())\n")
    res = run(str(bad), "-o", str(tmp_path / "fw"))
    assert res.returncode == 2 and f"{bad}:1:" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "fw").exists()
    res = run(str(tmp_path / "missing.bt"), "-o", str(tmp_path / "fw"))
    assert res.returncode == 2 and "no such file" in res.stderr
    (tmp_path / "file").write_text("x")
    res = run(str(FIG5), "-o", str(tmp_path / "file"))
    assert res.returncode == 2 and "not a directory" in res.stderr
    res = run(str(FIG5), "-o", str(tmp_path / "no" / "such" / "fw"))
    assert res.returncode == 2 and "no such folder" in res.stderr
    res = run(str(FIG5), "-o", str(tmp_path / "fw"), "--dlp-nest", "primary")
    assert res.returncode == 2 and "--dlp-nest and --dlp-food must differ" in res.stderr
    res = run(str(FIG5))
    assert res.returncode == 2 and "--output" in res.stderr


def test_missing_avr_gcc_is_reported_not_fatal(tmp_path):
    out = tmp_path / "fw"
    res = run(str(FIG5), "-o", str(out), "--json", env={"PATH": str(tmp_path)})
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["avr"] is None and "apt-get install gcc-avr" in report["avr_error"]


def test_sim_controller_firmware_json():
    if not shutil.which("cc") and not shutil.which("gcc"):
        pytest.skip("no C compiler: apt-get install gcc")
    res = run("sim", str(FIG5), "--runs", "10", "--controller", "firmware", "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["controller"] == "firmware" and report["runs"] == 10
    assert report["food"]["total"] > 0 and len(report["per_run"]) == 10


def test_sim_controller_firmware_missing_compiler(tmp_path):
    world = tmp_path / "world.toml"
    world.write_text('physics = "pymunk"\n')  # kbt's engine would ask for the compiler first
    res = run("sim", str(FIG5), "--runs", "10", "--controller", "firmware", "--world", str(world),
              env={"CC": "no-such-cc-kbt"})
    assert res.returncode == 2 and "no C compiler" in res.stderr and "apt-get install gcc" in res.stderr
    assert "Traceback" not in res.stderr and res.stderr.count("\n") == 1


def test_sim_controller_firmware_refuses_trails(tmp_path):
    res = run("sim", str(FIG5), "--controller", "firmware", "--trails", str(tmp_path / "t.png"))
    assert res.returncode == 2 and "--trails: not available with --controller firmware" in res.stderr


def test_wheel_carries_the_firmware_sources(tmp_path):
    import zipfile

    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                            str(tmp_path / "dist"), str(ROOT)], check=False, capture_output=True, text=True,
                           timeout=300)
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("kbt-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "site")
    assert {"kbt/firmware/c/controller.c", "kbt/firmware/c/kbt_host.c", "kbt/firmware/c/kbt_kilolib/kilolib.h",
            "kbt/firmware/c/kbt_kilolib/kilolib_stub.c"} <= names
    probe = ("from kbt.firmware import program_files; from kbt.parse import parse_tree; "
             "print(sorted(program_files(parse_tree('mf()'), 't')))")
    run_ = subprocess.run([sys.executable, "-c", probe], check=False, capture_output=True, text=True, cwd=tmp_path,
                          env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert run_.returncode == 0, run_.stderr
    assert "kbt_kilolib/kilolib.h" in run_.stdout

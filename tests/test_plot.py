"""kbt plot: Fig 3 from run directories."""

from __future__ import annotations

import json
import random
import xml.etree.ElementTree as ET

import pytest
from click.testing import CliRunner

from kbt.cli import main
from kbt.errors import UsageError
from kbt.evolve.run import HISTORY_COLUMNS
from kbt.plot import fig3, load_run, write_fig3

COLUMNS = ",".join(HISTORY_COLUMNS)


def _run_dir(path, lineages=4, generations=23, final=30, seed=0):
    rng = random.Random(seed)
    path.mkdir()
    rows = [COLUMNS]
    for li in range(lineages):
        best = 0.0
        for g in range(generations):
            best = max(best, rng.uniform(0, 0.02 * (1 + g / 10)))
            rows.append(f"{li},{g},{best},{best / 2},{best / 2},0.0,10,20,60,4,22,0,220,1.0,{g}")
    # Rows in generation order, as kbt evolve writes them.
    body = sorted(rows[1:], key=lambda r: (int(r.split(",")[1]), int(r.split(",")[0])))
    (path / "history.csv").write_text("\n".join([rows[0], *body]) + "\n")
    if final:
        (path / "final.json").write_text(json.dumps({"fitness": [rng.uniform(0, 0.1) for _ in range(final)]}))
    return path


def test_load_run_reads_lineage_curves(tmp_path):
    run = load_run(_run_dir(tmp_path / "a", lineages=3, generations=7))
    assert sorted(run.lineages) == [0, 1, 2] and all(len(c) == 7 for c in run.lineages.values())
    assert all(c == sorted(c) for c in run.lineages.values())
    assert len(run.final) == 30 and run.name == "a"


def test_figure_shows_the_max_across_lineages_and_a_box_every_five_generations(tmp_path):
    runs = [load_run(_run_dir(tmp_path / "a")),
            load_run(_run_dir(tmp_path / "b", lineages=2, seed=1, final=0))]
    fig = fig3(runs, every=5)
    left, right = fig.axes
    curves = [c for r in runs for c in r.lineages.values()]
    line = left.lines[0]
    assert list(line.get_ydata()) == [max(c[g] for c in curves) for g in range(23)]
    # Boxes at generations 0, 5, 10, 15, 20; one box on the right (only run "a" has a final).
    medians = [ln for ln in left.lines if ln.get_color() == "tab:orange" and len(ln.get_xdata())]
    assert [round(float(sum(m.get_xdata()) / len(m.get_xdata()))) for m in medians] == [0, 5, 10, 15, 20]
    for m, g in zip(medians, (0, 5, 10, 15, 20)):
        assert m.get_ydata()[0] == pytest.approx(_median([c[g] for c in curves]))
    assert [t.get_text() for t in right.get_xticklabels()] == ["a\nn=30"]


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2


def test_png_and_svg_are_written_and_svg_is_reproducible(tmp_path):
    run = _run_dir(tmp_path / "a")
    write_fig3([run], tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    write_fig3([run], tmp_path / "f.svg")
    first = (tmp_path / "f.svg").read_bytes()
    ET.fromstring(first)
    write_fig3([run], tmp_path / "f.svg")
    assert (tmp_path / "f.svg").read_bytes() == first


@pytest.mark.parametrize("setup, out, message", [
    (lambda d: None, "f.png", "no history.csv here"),
    (lambda d: (d / "history.csv").write_text("a,b\n1,2\n"), "f.png", "history.csv:2: expected lineage"),
    (lambda d: (d / "history.csv").write_text(COLUMNS + "\n"), "f.png", "no generations yet"),
    (lambda d: (d / "history.csv").write_bytes(b"lineage,\xff\n"), "f.png", "history.csv: not UTF-8 text"),
    (lambda d: (d / "history.csv").mkdir(), "f.png", "history.csv: is a directory"),
    (lambda d: _run_dir(d / "r") and None, "f.gif", "format comes from its name"),
])
def test_bad_inputs_are_clear_errors(tmp_path, setup, out, message):
    d = tmp_path / "d"
    d.mkdir()
    setup(d)
    target = d / "r" if (d / "r").exists() else d
    with pytest.raises(UsageError, match=message):
        write_fig3([target], tmp_path / out)


def test_cli(tmp_path):
    a, b = _run_dir(tmp_path / "a"), _run_dir(tmp_path / "b", seed=2)
    res = CliRunner().invoke(main, ["plot", str(a), str(b), "-o", str(tmp_path / "fig.png"), "--every", "10"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fig.png").stat().st_size > 10_000
    res = CliRunner().invoke(main, ["plot", str(tmp_path / "nope"), "-o", str(tmp_path / "x.png")])
    assert res.exit_code == 2 and "no history.csv" in res.output

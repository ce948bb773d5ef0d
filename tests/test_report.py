"""kbt report: Table 4 per lineage, and --reevaluate (resumable, locked)."""

from __future__ import annotations

import json
import math
import statistics

import pytest
from test_evolve_cli import SMALL_WORLD, kbt
from test_evolve_loop import CFG, Counting

from kbt.errors import UsageError
from kbt.evolve.evaluate import Evaluator, Interrupted
from kbt.evolve.report import lineage_rows, markdown, ranked, reevaluate, summary, usage
from kbt.evolve.run import CHECKPOINT, FINAL, Evolution, EvolveConfig
from kbt.parse import parse_tree
from kbt.simplify import Size, simplify


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "small.toml"
    path.write_text(SMALL_WORLD)
    return path


def _run(tmp_path, name="run", **change):
    cfg = EvolveConfig(**{**CFG.__dict__, **change})
    ev = Evolution(cfg, tmp_path / name, Evaluator("{}", Counting()))
    ev.run()
    return ev


def test_usage_marks_entries_and_kinds():
    tree = parse_tree("selm2(seqm2(ifltcon(detected_food, 0.5), set(send_signal, 1.0)), "
                      "probm2(0.5, repeat(3, mf()), successd(ifgevar(density, delta_dist_nest))))")
    assert usage(tree) == ([2, 4, 6, 9], ["seq", "sel", "prob", "repeat", "if", "set", "dec"])
    assert usage(parse_tree("mf()")) == ([], [])


def test_rows_describe_each_lineage_best(tmp_path):
    ev = _run(tmp_path, lineages=3)
    rows = lineage_rows(tmp_path / "run")
    assert [r["lineage"] for r in rows] == [0, 1, 2]
    for r, lin, e in zip(rows, ev.lineages, ev.final["lineages"]):
        best = ev.lineage_best(lin)
        assert (r["tree"], r["fitness"], r["generation"]) == (best.tree, best.fitness, best.generation)
        assert r["mean"] == pytest.approx(statistics.fmean(e["fitness"]))
        assert r["sd"] == pytest.approx(statistics.stdev(e["fitness"]))
        assert r["sem"] == pytest.approx(r["sd"] / math.sqrt(CFG.final_runs))
        tree = parse_tree(best.tree)
        assert r["before"] == Size.of(tree).as_dict() and r["after"] == Size.of(simplify(tree)).as_dict()
        assert (r["entries"], r["kinds"]) == usage(simplify(tree))
        assert r["history_max"] == max(h["max"] for h in lin.history)
        assert r["simulations"] == sum(h["simulations"] for h in lin.history)
    top = ranked(rows)
    assert [r["rank"] for r in top] == [1, 2, 3]
    assert [r["fitness"] for r in top] == sorted((r["fitness"] for r in rows), reverse=True)
    by_mean = ranked(rows, "mean")
    assert [r["mean"] for r in by_mean] == sorted((r["mean"] for r in rows), reverse=True)
    s = summary(rows)
    assert s["best_mean"] == max(r["mean"] for r in rows)
    assert s["median_mean"] == statistics.median(r["mean"] for r in rows)
    md = markdown(top, multi=False).splitlines()
    assert md[0].startswith("| rank | lin | fitness |") and len(md) == 2 + 3 + 2
    assert all(line.count("|") == md[0].count("|") for line in md[:5])


def test_reevaluate_fills_a_run_without_final_and_resumes_after_a_stop(tmp_path):
    ref = _run(tmp_path, "ref", final_runs=7)
    _run(tmp_path, "cut", final_runs=0)
    assert not (tmp_path / "cut" / FINAL).exists()
    calls = {"n": 0}

    def stop() -> int:  # stop after the first lineage's re-evaluation is checkpointed
        data = json.loads((tmp_path / "cut" / CHECKPOINT).read_text())
        calls["n"] += 1
        return 130 if data["final"] and len(data["final"]["lineages"]) == 1 else 0

    with pytest.raises(Interrupted) as info:
        reevaluate(tmp_path / "cut", 7, Evaluator("{}", Counting()), should_stop=stop)
    assert "during the final re-evaluation" in str(info.value)
    assert f"continue with: kbt report --reevaluate {tmp_path / 'cut'}" in str(info.value)
    fn = Counting()
    assert reevaluate(tmp_path / "cut", 7, Evaluator("{}", fn)) == 1  # only the missing lineage
    assert len(fn.calls) == 3  # one lineage, batches of 3 runs: 0-2, 3-5, 6
    final = json.loads((tmp_path / "cut" / FINAL).read_text())
    want = json.loads((tmp_path / "ref" / FINAL).read_text())
    assert final == want
    assert reevaluate(tmp_path / "cut", 7, Evaluator("{}", Counting())) == 0  # nothing left to do
    assert ref.final["lineages"] == final["lineages"]


def test_reevaluate_refuses_an_unfinished_run(tmp_path):
    def stop():
        return 143 if holder["ev"].generation == 2 else 0

    holder = {}
    ev = Evolution(CFG, tmp_path / "u", Evaluator("{}", Counting()), should_stop=stop)
    holder["ev"] = ev
    with pytest.raises(Interrupted):
        ev.run()
    with pytest.raises(UsageError, match="the run is not finished"):
        reevaluate(tmp_path / "u", None, Evaluator("{}", Counting()))


def test_report_reads_runs_from_before_per_lineage_finals(tmp_path):
    ev = _run(tmp_path)
    path = tmp_path / "run" / CHECKPOINT
    data = json.loads(path.read_text())
    top = {k: v for k, v in data["final"].items() if k not in ("lineages", "sem")}
    data["final"] = top  # the format of a run made before this change
    path.write_text(json.dumps(data))
    rows = lineage_rows(tmp_path / "run")
    best = ev.best()
    with_final = [r for r in rows if r["mean"] is not None]
    assert [r["lineage"] for r in with_final] == [best.lineage]
    assert reevaluate(tmp_path / "run", None, Evaluator("{}", Counting())) == CFG.lineages
    assert all(r["mean"] is not None for r in lineage_rows(tmp_path / "run"))


def test_report_on_the_command_line(world, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d, seed in ((a, "1"), (b, "2")):
        kbt("evolve", "-o", str(d), "--world", str(world), "--generations", "3", "--population", "6",
            "--lineages", "2", "--final-runs", "0" if d == b else "6", "--seed", seed, "-q")
    out = json.loads(kbt("report", str(a), "--json").stdout)
    assert len(out["rows"]) == 2 and out["summary"]["reevaluated"] == 2
    assert all(r["final_runs"] == 6 for r in out["rows"])
    proc = kbt("report", str(a), str(b), "--markdown")
    assert proc.stdout.startswith("| rank | run | lin |") and proc.stdout.count("\n| ") == 4  # rows
    text = kbt("report", str(a)).stdout
    assert "Table 4" in text and "re-evaluated" in text
    kbt("report", "--reevaluate", str(b), "--final-runs", "5")
    out = json.loads(kbt("report", str(b), "--json", "--sort", "mean").stdout)
    assert [r["final_runs"] for r in out["rows"]] == [5, 5]
    assert [r["mean"] for r in out["rows"]] == sorted((r["mean"] for r in out["rows"]), reverse=True)
    assert json.loads((b / FINAL).read_text())["runs"] == 5


@pytest.mark.parametrize("args, message", [
    (["--json", "--markdown"], "choose one"),
    (["--final-runs", "5"], "belong to --reevaluate"),
    (["--workers", "2"], "belong to --reevaluate"),
    (["--reevaluate", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "choose one"),
])
def test_report_option_errors(tmp_path, args, message):
    run = tmp_path / "r"
    _run(tmp_path, "r")
    proc = kbt("report", str(run), *args, check=False)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_report_input_errors(tmp_path):
    proc = kbt("report", str(tmp_path), check=False)
    assert proc.returncode == 2 and "no checkpoint.json here" in proc.stderr
    (tmp_path / CHECKPOINT).write_text("{")
    proc = kbt("report", str(tmp_path), check=False)
    assert proc.returncode == 2 and "not valid JSON" in proc.stderr and "Traceback" not in proc.stderr
    proc = kbt("report", str(tmp_path), str(tmp_path), check=False)
    assert proc.returncode == 2 and "twice" in proc.stderr

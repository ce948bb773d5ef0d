"""More edges of the evolution loop, found by mutation testing (see test_evolve_fast.py)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from test_evolve_fast import TINY, Calls, cfg_of, record

from kbt.evolve.convert import from_node, text_of
from kbt.evolve.evaluate import Evaluator
from kbt.evolve.operators import Individual
from kbt.evolve.run import Best, Evolution, Lineage, Progress, dumps
from kbt.parse import parse_tree


@pytest.fixture
def out():
    """A fresh output folder, in memory where possible (as in test_evolve_fast.py)."""
    d = Path(tempfile.mkdtemp(prefix="kbt-evolve-fast-", dir="/dev/shm" if os.access("/dev/shm", os.W_OK) else None))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_history_csv_has_unix_line_ends(out):
    record(cfg_of(generations=1, final_runs=0), out)
    text = (out / "history.csv").read_bytes()
    assert b"\r" not in text and text.endswith(b"\n") and text.count(b"\n") == 1 + 2


def _ind(text: str, fitness: float, born: int) -> Individual:
    ind = Individual(from_node(parse_tree(text)))
    ind.fitness.values = (fitness,)
    ind.born = born
    return ind


def test_ties_go_to_the_first_individual_and_the_lowest_lineage(out):
    ev = Evolution(TINY, out, Evaluator("WORLD", Calls()))
    ev.lineages = [Lineage(0, (), [_ind("mf()", 0.25, 0), _ind("ml()", 0.5, 1), _ind("mr()", 0.5, 2)]),
                   Lineage(1, (), [_ind("seqm2(mf(), ml())", 0.5, 0), _ind("selm2(mr(), ml())", 0.5, 3)])]
    assert ev.lineage_best(ev.lineages[0]) == Best("ml()", 0.5, 0, 1)
    assert ev.lineage_best(ev.lineages[1]) == Best("seqm2(mf(), ml())", 0.5, 1, 0)
    assert ev.best() == Best("ml()", 0.5, 0, 1)
    ev.lineages[1].population[1].fitness.values = (0.75,)
    assert ev.best() == Best("selm2(mr(), ml())", 0.75, 1, 3)
    assert [text_of(i) for i in ev.lineages[0].population] == ["mf()", "ml()", "mr()"]


def test_files_never_hold_nan_or_infinity():
    assert json.loads(dumps({"a": [1.5, None]})) == {"a": [1.5, None]}
    assert dumps({"a": 1}) == '{\n "a": 1\n}\n'
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError):
            dumps({"a": bad})


def test_the_simplified_best_so_far_during_a_run(out):
    from kbt.format import format_tree
    from kbt.simplify import simplify

    seen = {}

    class P(Progress):
        # A generation's outputs are on disk when it is reported.
        def generation(self, generation, best, mean, evaluations):
            if generation == 0:
                seen["bt"] = (out / "best.bt").read_text()
                seen["simple"] = (out / "best.simplified.bt").read_text()
                seen["best"] = holder["ev"].best()

    holder = {}
    holder["ev"] = Evolution(TINY, out, Evaluator("WORLD", Calls()), progress=P())
    holder["ev"].run()
    head = [line for line in seen["bt"].splitlines() if line.startswith("# ")]
    b = seen["best"]
    assert head[0] == f"# kbt evolve: fittest individual so far, lineage {b.lineage}, generation {b.generation}"
    head[0] = (f"# kbt evolve: fittest individual so far, simplified by kbt simplify, lineage {b.lineage}, "
               f"generation {b.generation}")
    assert seen["simple"] == "\n".join(head) + "\n" + format_tree(simplify(parse_tree(b.tree)))


def test_savings_counters_of_a_generation_with_several_merges(out):
    from test_evolve_fast import expected_rows, read_history

    cfg = cfg_of(savings=True, generations=2, population=8, seed=24)
    _, _, rec, _ = record(cfg, out)
    rows = expected_rows(cfg, rec.snaps, savings=True)
    assert max(r["merged"] for r in rows) >= 2 and max(r["static"] for r in rows) >= 2
    assert read_history(out / "history.csv") == rows


def test_the_output_folder_and_its_parents_are_made(out):
    ev = Evolution(cfg_of(generations=1, final_runs=0), out / "a" / "b", Evaluator("WORLD", Calls()))
    ev.run()
    assert (out / "a" / "b" / "checkpoint.json").is_file()


def test_islands_with_a_migration_every_generation(out, monkeypatch):
    import kbt.evolve.run as run_module

    at = []
    real = run_module._migrate

    def watched(pops, k):
        at.append(holder["ev"].generation + 1)  # the generation being committed
        real(pops, k)

    monkeypatch.setattr(run_module, "_migrate", watched)
    holder = {}
    holder["ev"] = Evolution(cfg_of(strategy="islands", generations=3, migration_interval=1, final_runs=0), out,
                             Evaluator("WORLD", Calls()))
    holder["ev"].run()
    assert at == [1, 2]  # never generation 0


def test_depth_bounds_no_tree_fits_are_refused_up_front():
    from kbt.errors import UsageError
    from kbt.evolve.operators import Variation
    from kbt.evolve.run import EvolveConfig

    with pytest.raises(UsageError) as info:
        EvolveConfig(variation=Variation(init_min_depth=20, init_max_depth=20)).check()
    assert str(info.value) == ("--init-min-depth/--init-max-depth 20..20: random trees of 20..20 levels do not "
                               "fit the kilobot's tree memory (at most 512 nodes): 100 tries in a row grew past "
                               "it; lower the minimum depth")

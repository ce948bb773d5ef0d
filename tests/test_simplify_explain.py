"""kbt simplify's explanations, exactly: every reason, where it points, and the JSON.

Users read `--explain` and pipelines read `--json`, so both are pinned in
tests/golden/simplify_explain.json: for every golden tree of
tests/fixtures/simplify/ and for the cases below (written to reach each
wording: plural and singular, both sides of every `if` in a message, a node
left with one child), the simplified tree, before/after sizes, the
assumptions and each rewrite (rule, line, column, original node, reason).
Cases named `rule:NAME/...` run that one rule alone (some wordings, such as
a node left with no children, cannot survive the whole simplifier).

After a deliberate change of wording, regenerate and review the diff:

    python tests/test_simplify_explain.py --write-golden
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from kbt.format import format_tree
from kbt.nodes import tree_bytes
from kbt.parse import parse_tree
from kbt.simplify import RANGE_RULES, RULES, Size, explain, explain_text, node_positions
from kbt.simplify.engine import Rewrite, origin_of

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures" / "simplify"
GOLDEN = ROOT / "tests" / "golden" / "simplify_explain.json"
BY_NAME = {r.name: r for r in RULES + RANGE_RULES}

# name: tree text.  "ranges:" names run with --assume-ranges.
CASES = {
    # constant_entries: a comparison decided to succeed; an entry read twice is named once.
    "constant_entries/decided_succeeds": "selm2(ifgevar(scratchpad, send_signal), mf())",
    "constant_entries/same_entry_twice": "selm2(ifltvar(scratchpad, scratchpad), mf())",
    "constant_entries/set_to_zero_read": "seqm3(set(send_signal, 0.0), ifltvar(send_signal, density), mf())",
    # static_compares: one and two writable entries held, three and four values.
    "static_compares/two_entries_held":
        "seqm4(set(scratchpad, 1.0), set(send_signal, -1.0), ifgevar(scratchpad, send_signal), mf())",
    "static_compares/three_values":
        "seqm4(set(scratchpad, 0.5), set(scratchpad, 1.0), ifltcon(scratchpad, 2.0), mf())",
    "static_compares/four_values":
        "seqm5(set(scratchpad, 0.5), set(scratchpad, 1.0), set(scratchpad, 1.5), ifltcon(scratchpad, -1.0), mf())",
    "static_compares/constant_left": "seqm3(set(scratchpad, 2.0), ifge(3.0, scratchpad), mf())",
    "static_compares/lt_itself": "selm2(ifltvar(density, density), mr())",
    # assumed_ranges: a binary sensor against a written entry, density, both sides.
    "ranges:assumed_ranges/binary_vs_entry":
        "seqm3(set(scratchpad, -1.0), ifgevar(detected_food, scratchpad), mf())",
    "ranges:assumed_ranges/density_fails": "selm2(ifltcon(density, 0.0), mf())",
    "ranges:assumed_ranges/binary_fails": "selm2(ifgecon(carrying_food, 1.5), ml())",
    "ranges:assumed_ranges/received_lt": "seqm2(ifltcon(received_signal, 2.0), mr())",
    "ranges:assumed_ranges/undecided_kept": "seqm2(ifltcon(received_signal, 0.5), mr())",
    # known_conditions: a selector and the negation (succeeds); a write between forgets.
    "known_conditions/selector_negation":
        "selm4(ifgecon(density, 0.5), iflt(0.5, delta_density), ifltcon(density, 0.5), mf())",
    "known_conditions/write_forgets":
        "seqm4(ifgecon(scratchpad, 0.5), set(scratchpad, 1.0), ifgecon(scratchpad, 0.5), mf())",
    "known_conditions/other_write_kept":
        "seqm4(ifgecon(delta_density, 0.5), set(send_signal, 1.0), ifgecon(delta_density, 0.5), mf())",
    # dead_sets: send_signal only ever 0, scratchpad read but only 0.
    "dead_sets/scratchpad_read_only_zero": "seqm3(set(scratchpad, 0.0), ifgevar(scratchpad, density), mf())",
    # decorators: nested ones, a failured around a child that never succeeds.
    "decorators/nested_kept_child":
        "failured(successd(seqm2(ifgecon(density, 0.5), mf())))",
    "decorators/never_succeeds": "failured(seqm2(mf(), failurel()))",
    "decorators/failured_pure": "seqm2(failured(ifgecon(density, 0.5)), mf())",
    # probm: a probability too small to move the running sum; one cut child; draws kept.
    "probm/too_small": "probm3(0.5, 1e-09, mf(), ml(), mr())",
    "probm/cut_one": "probm3(0.75, 0.5, mf(), ml(), mr())",
    "probm/identical_moves": "probm2(0.3, seqm2(mf(), mr()), seqm2(mf(), mr()))",
    # prune: drop in a selector, cut after a failure in a sequence of three.
    "prune/selector_drop": "selm3(ifgecon(density, 0.5), failurel(), mf())",
    "prune/cut_three": "seqm5(mf(), failurel(), ml(), mr(), mf())",
    # repeats: repeat(n, repeat(m, ...)) at the limit and past it.
    "repeats/nested_at_limit": "repeat(5, repeat(51, mf()))",
    "repeats/nested_past_limit": "repeat(4, repeat(64, mf()))",
    # size_guard: a constant of the original stays put; the first new one goes back.
    "size_guard/first_in_preorder":
        "seqm2(ifgecon(detected_food, 0.0), ifgevar(density, send_signal))",
    "size_guard/two_operands": "seqm2(ifgevar(send_signal, density), ifgevar(density, scratchpad))",
    # flatten: a selector in a selector; nothing to do at all.
    "flatten/selectors": "selm2(selm2(ifgecon(density, 0.5), ml()), mr())",
    "nothing/plain": "seqm2(ifgecon(density, 0.5), mf())",
    # Rules alone: wordings the whole simplifier never shows.
    "rule:dead_conditions/one_child_left": "seqm2(ifgecon(density, 0.5), failurel())",
    "rule:dead_conditions/selector_one_left": "selm2(ifgecon(density, 0.5), successl())",
    "rule:dead_conditions/none_left_of_three": "seqm3(mf(), ifgecon(density, 0.5), failurel())",
    "rule:constant_status/selector_succeeds": "selm2(successl(), mf())",
    "rule:static_compares/written_twice": "seqm3(set(send_signal, 2.0), set(send_signal, 3.0), "
                                           "ifltcon(send_signal, 4.0))",
    "rule:probm/cut_with_draws": "probm3(1.0, 0.5, mf(), ml(), mr())",
    "rule:flatten/nested_sequences": "seqm2(seqm2(mf(), ml()), mr())",
}


def _fixture_cases() -> dict[str, tuple[str, bool]]:
    out = {}
    for p in sorted(FIXTURES.glob("*/*.before.bt")):
        rule = p.parent.name
        ranges = rule != "all" and BY_NAME[rule].assume_ranges
        out[f"fixture:{rule}/{p.name.removesuffix('.before.bt')}"] = (p.read_text(encoding="utf-8"), ranges)
    return out


def all_cases() -> dict[str, tuple[str, bool]]:
    out = _fixture_cases()
    out.update({name: (text, name.startswith("ranges:")) for name, text in CASES.items()})
    return out


def explained(name: str, text: str, ranges: bool) -> dict:
    """What the golden file holds for one case: the JSON of `kbt simplify --json`
    (but the source), or for `rule:` cases that one rule's rewrites."""
    if name.startswith("rule:"):
        rule = BY_NAME[name.removeprefix("rule:").split("/")[0]]
        tree = parse_tree(text)
        log: list[Rewrite] = []
        out, _ = rule.apply(tree, origin_of(tree), log)
        pos = node_positions(text)
        return {"tree": format_tree(out, compact=True),
                "rewrites": [Rewrite(r.rule, r.node, r.reason, *pos[r.node]).as_dict() for r in log]}
    result = explain_text(text, name, ranges)
    return {"tree": format_tree(result.tree, compact=True), **result.as_dict()}


def golden_now() -> dict:
    return {"regenerate": "python tests/test_simplify_explain.py --write-golden",
            "cases": {name: explained(name, text, ranges) for name, (text, ranges) in all_cases().items()}}


GOLDEN_DATA = json.loads(GOLDEN.read_text(encoding="utf-8")) if GOLDEN.exists() else {"cases": {}}


def test_the_golden_file_covers_exactly_the_cases():
    assert set(GOLDEN_DATA["cases"]) == set(all_cases())


@pytest.mark.parametrize("name", list(all_cases()))
def test_explanation_is_the_golden_one(name: str):
    text, ranges = all_cases()[name]
    assert explained(name, text, ranges) == GOLDEN_DATA["cases"][name]


def test_every_rule_and_wording_is_in_the_golden_file():
    # Not vacuous: every rule's reasons appear, and the message forks do both ways.
    reasons = [(r["rule"], r["reason"]) for case in GOLDEN_DATA["cases"].values() for r in case["rewrites"]]
    assert {rule for rule, _ in reasons} == set(BY_NAME) | {"size_guard"}
    text = "\n".join(reason for _, reason in reasons)
    for phrase in ("is left with one child", "the child after it", "children after it",
                   "its last child", "its last 2 children", "too small to change the running sum",
                   "has probability 0.0: never chosen", "succeeded earlier", "failed earlier",
                   "here always succeeds", "here always fails", "is never written (always 0.0)",
                   "is only ever set to 0.0, its initial value", ", ...", "0.0 and 0.5 and 1.0",
                   "density >= 0", "detected_food is 0 or 1",
                   "never succeeds, so failured", "never fails, so successd", "(its draws are no longer used)"):
        assert phrase in text, phrase


def test_explain_positions_point_at_the_node_each_reason_names():
    # Independent of the golden file: the (line, column) of each rewrite is where
    # the original node it names starts in the text.
    text = "seqm3(\n  set(scratchpad, 0.5),\n  successd(\n    ifgecon(density, 0.1)),\n  mf())\n"
    result = explain_text(text)
    lines = text.splitlines()
    starts = {(r.line, r.column): lines[r.line - 1][r.column - 1:] for r in result.rewrites}
    assert [(r.rule, r.line, r.column) for r in result.rewrites] == [
        ("dead_sets", 2, 3), ("decorators", 3, 3), ("prune", 2, 3), ("prune", 3, 3)]
    assert starts[(2, 3)].startswith("set(") and starts[(3, 3)].startswith("successd(")
    assert [r.node for r in result.rewrites] == [1, 2, 1, 2]
    assert explain(parse_tree(text)).rewrites[0].line is None  # no positions given: index only


def test_size_reads_singular_and_plural():
    assert str(Size(1, 2, 1)) == "1 node, 2 bytes, depth 1"
    assert str(Size(2, 6, 2)) == "2 nodes, 6 bytes, depth 2"
    assert Size(3, 11, 2).as_dict() == {"nodes": 3, "bytes": 11, "depth": 2}


def test_cli_json_and_explain_in_process():
    # The command line's own layout, in-process (so mutation testing sees it).
    from kbt.cli.simplify import simplify as command

    tree = "seqm3(\n  set(scratchpad, 0.5),\n  ifltcon(density, 0.0),\n  mf())\n"
    runner = CliRunner()
    res = runner.invoke(command, ["--json", "--assume-ranges", "-"], input=tree)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout) == {
        "source": "<stdin>", "tree": "failurel()\n",
        "before": {"nodes": 4, "bytes": 25, "depth": 2}, "after": {"nodes": 1, "bytes": 2, "depth": 1},
        "assumptions": ["received_signal, detected_food and carrying_food are 0 or 1", "density >= 0"],
        "rewrites": [
            {"rule": "assumed_ranges", "line": 3, "column": 3, "node": 2,
             "reason": "assuming density >= 0 (--assume-ranges), ifltcon(density, 0.0) always fails: failurel()"},
            {"rule": "dead_sets", "line": 2, "column": 3, "node": 1,
             "reason": "scratchpad is never read, so set(scratchpad, 0.5) has no effect: successl()"},
            {"rule": "constant_status", "line": 1, "column": 1, "node": 0,
             "reason": "seqm3(successl(), failurel(), mf()) never returns RUNNING, does nothing and always "
                       "fails: failurel()"},
        ]}
    plain = "seqm2(ifgecon(density, 0.5), mf())\n"
    res = runner.invoke(command, ["--explain", "--compact", "-"], input=plain)
    assert res.stdout == plain
    size = f"3 nodes, {tree_bytes(parse_tree(plain))} bytes, depth 2"
    assert res.stderr == f"no rewrites: nothing to simplify\nbefore: {size}\nafter:  {size}\n"


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-golden"]:
        sys.exit(__doc__)
    GOLDEN.write_text(json.dumps(golden_now(), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {GOLDEN}")

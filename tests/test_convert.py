"""kbt convert: round-trips through BT.CPP XML and JSON, and located errors for what cannot map."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from kbt.convert import from_btcpp, from_json, sniff, to_btcpp, to_json
from kbt.errors import TreeError
from kbt.format import format_tree
from kbt.parse import parse_tree
from kbt.randtree import random_tree

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "trees").glob("*.bt")) + sorted((ROOT / "tests" / "fixtures" / "interop").glob("*.bt"))


def kbt(*args: str, data: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kbt", *args], input=data, capture_output=True, timeout=60,
                          check=False)


def test_random_trees_round_trip_through_xml_and_json():
    rng = random.Random(2016)
    for _ in range(400):
        tree = random_tree(rng, max_depth=rng.randint(1, 7))
        text = format_tree(tree)
        via_xml = from_btcpp(to_btcpp(tree))
        via_json = from_json(to_json(tree))
        assert format_tree(via_xml) == text
        assert format_tree(via_json) == text
        assert via_xml == tree and via_json == tree
        # probm draw streams survive too (pre-order tags)
        assert [getattr(n, "tag", None) for n in _walk(via_xml)] == [getattr(n, "tag", None) for n in _walk(tree)]


def _walk(n):
    yield n
    for c in n.children:
        yield from _walk(c)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_examples_round_trip(path):
    tree = parse_tree(path.read_text(encoding="utf-8"))
    assert from_btcpp(to_btcpp(tree)) == tree and from_json(to_json(tree)) == tree


PIPED = [ROOT / "trees" / "paper_fig5.bt", ROOT / "trees" / "random_walk.bt"]


@pytest.mark.parametrize("path", PIPED, ids=[p.name for p in PIPED])
def test_examples_round_trip_on_the_command_line(path):
    want = format_tree(parse_tree(path.read_text(encoding="utf-8")))
    xml = kbt("convert", str(path), "--to", "btcpp")
    assert xml.returncode == 0, xml.stderr
    js = kbt("convert", "-", "--to", "json", data=xml.stdout)
    assert js.returncode == 0, js.stderr
    assert json.loads(js.stdout)["format"] == "kbt-tree-1"
    back = kbt("convert", "-", "--to", "bt", data=js.stdout)
    assert back.returncode == 0, back.stderr
    assert back.stdout.decode() == want


def test_xml_uses_the_semantic_mapping():
    tree = parse_tree("selm2(seqm2(ifltcon(density, 0.1), set(scratchpad, 1)), "
                      "repeat(3, probm2(0.5, mf(), successd(ml()))))")
    xml = to_btcpp(tree)
    assert '<root BTCPP_format="4" main_tree_to_execute="MainTree">' in xml
    assert "<Fallback>" in xml and "<Sequence>" in xml and "SequenceWithMemory" not in xml
    assert '<ScriptCondition code="density &lt; 0.10000000149011612"/>' in xml
    assert '<Script code="scratchpad := 1.0"/>' in xml
    assert '<KbtRepeat count="3">' in xml and "<Repeat" not in xml
    assert '<KbtProbm probs="0.5">' in xml and "<ForceSuccess>" in xml
    for ident in ("MoveForward", "TurnLeft", "TurnRight", "KbtRepeat", "KbtProbm"):
        assert f'ID="{ident}"' in xml.split("<TreeNodesModel>")[1]


def test_xml_import_accepts_other_spellings_of_the_subset():
    xml = """<?xml version="1.0"?>
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Part">
    <Control ID="Fallback" name="pick">
      <Condition ID="ScriptCondition" code="0.5 &gt; density"/>
      <Action ID="MoveForward"/>
    </Control>
  </BehaviorTree>
  <BehaviorTree ID="Main">
    <Sequence name="top">
      <ScriptCondition code="delta_dist_food&lt;=scratchpad"/>
      <SubTree ID="Part"/>
      <Script code="send_signal = -2"/>
      <ForceFailure><AlwaysSuccess/></ForceFailure>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel><Action ID="MoveForward"/></TreeNodesModel>
</root>
"""
    got = format_tree(from_btcpp(xml), compact=True)
    assert got == ("seqm4(ifgevar(scratchpad, delta_dist_food), selm2(ifltcon(density, 0.5), mf()), "
                   "set(send_signal, -2.0), failured(successl()))\n")


BAD_XML = [
    ("<root><BehaviorTree ID='A'><AlwaysSuccess/></BehaviorTree></root>", 1, 1, "BTCPP_format"),
    (('<root BTCPP_format="4">\n<BehaviorTree ID="A">\n  <SequenceWithMemory><AlwaysSuccess/><AlwaysFailure/>'
     "</SequenceWithMemory>\n</BehaviorTree></root>"), 3, 3, "does not restart after a FAILURE"),
    (('<root BTCPP_format="4">\n<BehaviorTree ID="A">\n <Repeat num_cycles="2"><AlwaysSuccess/></Repeat>'
     "</BehaviorTree></root>"), 3, 2, "repeats within one tick"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<Sequence><AlwaysSuccess/>\n  <Sleep msec="5"/></Sequence>'
     "</BehaviorTree></root>"), 3, 3, "Sleep: no kbt node"),
    ('<root BTCPP_format="4"><BehaviorTree ID="A"><Sequence><AlwaysSuccess/></Sequence></BehaviorTree></root>',
     1, 45, "2 to 63 children"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<ScriptCondition code="density == 1"/>'
     "</BehaviorTree></root>"), 2, 1, "only 'a < b'"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<ScriptCondition code="food &lt; 1"/>'
     "</BehaviorTree></root>"), 2, 1, "'food' is not a kbt blackboard entry"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<Script code="density := 1"/>'
     "</BehaviorTree></root>"), 2, 1, "set cannot write density"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<KbtRepeat count="0"><MoveForward/></KbtRepeat>'
     "</BehaviorTree></root>"), 2, 1, "repeat count must be 1..255"),
    (('<root BTCPP_format="4"><BehaviorTree ID="A">\n<KbtProbm probs="0.5;0.5"><MoveForward/><TurnLeft/></KbtProbm>'
     "</BehaviorTree></root>"), 2, 1, "needs 1 probabilities"),
    ('<root BTCPP_format="4"><BehaviorTree ID="A">\n<MoveForward speed="2"/></BehaviorTree></root>',
     2, 1, "unknown port 'speed'"),
    ('<root BTCPP_format="4"><BehaviorTree ID="A">\n<AlwaysSuccess _skipIf="x"/></BehaviorTree></root>',
     2, 1, "_skipIf"),
    ('<root BTCPP_format="4"><BehaviorTree ID="A">\n<SubTree ID="A"/></BehaviorTree></root>', 2, 1, "includes itself"),
    ('<root BTCPP_format="4"><BehaviorTree ID="A"><Sequence></BehaviorTree></root>', 1, 57, "mismatched tag"),
    ('<root BTCPP_format="4" main_tree_to_execute="B"><BehaviorTree ID="A"><AlwaysSuccess/></BehaviorTree></root>',
     1, 1, "no BehaviorTree with that ID"),
]


@pytest.mark.parametrize("xml,line,col,words", BAD_XML, ids=[w for *_, w in BAD_XML])
def test_xml_that_cannot_map_is_a_located_error(xml, line, col, words):
    with pytest.raises(TreeError) as err:
        from_btcpp(xml, "t.xml")
    first = str(err.value).splitlines()[0]
    assert first.startswith(f"t.xml:{line}:{col}: "), first
    assert words in first


BAD_JSON = [
    ('{"format": "kbt-tree-1", "tree": {"node": "seqm", "children": [\n {"node": "mf"}]}}', 1, 34, "2 to 63"),
    ('{"format": "kbt-tree-1", "tree": {"node": "seqm", "children": [\n {"node": "mf"},\n {"node": "jump"}]}}',
     3, 2, "\"node\" must be one of"),
    ('{"format": "kbt-tree-1", "tree":\n  {"node": "repeat", "count": 1.5, "children": [{"node": "mf"}]}}', 2, 3,
     "whole number"),
    ('{"format": "kbt-tree-1", "tree": {"node": "set", "entry": "motors", "value": 1}}', 1, 34, "cannot write motors"),
    ('{"format": "kbt-tree-1", "tree": {"node": "ifge", "left": 1, "right": 2}}', 1, 34, "two constants"),
    ('{"format": "kbt-tree-1", "tree": {"node": "mf", "speed": 2}}', 1, 34, "unknown key 'speed'"),
    ('{"format": "kbt-tree-2", "tree": {"node": "mf"}}', 1, 1, "kbt-tree-1"),
    ('{"node": "mf"', 1, 14, "not valid JSON"),
]


@pytest.mark.parametrize("text,line,col,words", BAD_JSON, ids=[w for *_, w in BAD_JSON])
def test_bad_json_is_a_located_error(text, line, col, words):
    with pytest.raises(TreeError) as err:
        from_json(text, "t.json")
    first = str(err.value).splitlines()[0]
    assert first.startswith(f"t.json:{line}:{col}: "), first
    assert words in first


def test_a_bare_node_object_is_accepted():
    assert format_tree(from_json('{"node": "successd", "children": [{"node": "ml"}]}')) == "successd(\n    ml())\n"


def test_sniff():
    assert sniff("  # c\n<root/>") == "xml"
    assert sniff('\n{"node": "mf"}') == "json"
    assert sniff("# header\nmf()") == "bt"


def test_cli_errors_exit_2_without_traceback(tmp_path):
    bad = tmp_path / "t.xml"
    bad.write_text('<root BTCPP_format="4"><BehaviorTree ID="A"><Inverter><AlwaysSuccess/></Inverter>'
                   "</BehaviorTree></root>")
    r = kbt("convert", str(bad), "--to", "bt")
    assert r.returncode == 2
    assert r.stderr.decode().startswith(f"{bad}:1:45: Inverter cannot be converted")
    assert b"Traceback" not in r.stderr
    r = kbt("convert", str(tmp_path / "missing.bt"), "--to", "json")
    assert r.returncode == 2 and b"no such file" in r.stderr


def test_cli_writes_output_file(tmp_path):
    out = tmp_path / "t.xml"
    r = kbt("convert", str(ROOT / "trees" / "homing.bt"), "--to", "btcpp", "-o", str(out))
    assert r.returncode == 0 and r.stdout == b""
    assert format_tree(from_btcpp(out.read_text())) == format_tree(parse_tree((ROOT / "trees" / "homing.bt").read_text()))


def test_json_exports_follow_the_documented_schema():
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((ROOT / "docs" / "kbt-tree-1.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    rng = random.Random(99)
    for _ in range(60):
        validator.validate(json.loads(to_json(random_tree(rng))))
    for bad in ('{"node": "seqm", "children": [{"node": "mf"}]}', '{"node": "set", "entry": "density", "value": 1}',
                '{"node": "repeat", "count": 0, "children": [{"node": "mf"}]}', '{"node": "mf", "x": 1}'):
        assert not validator.is_valid(json.loads(bad))
        with pytest.raises(TreeError):
            from_json(bad)

"""kbt convert: a tree between kbt text, BehaviorTree.CPP 4 XML and kbt's JSON form."""

from __future__ import annotations

import click

from kbt.io import read_text, write_output

from .common import tree_file

SUFFIX = {".xml": "xml", ".json": "json", ".bt": "bt"}


@click.command()
@tree_file
@click.option("--to", "to", type=click.Choice(["btcpp", "json", "bt"]), required=True,
              help="btcpp: BehaviorTree.CPP 4 XML with a TreeNodesModel (Groot2 opens it); "
                   "json: kbt-tree-1; bt: kbt's canonical text.")
@click.option("--from", "from_", type=click.Choice(["btcpp", "json", "bt"]),
              help="Input format (default: from the file's suffix, else from its first character).")
@click.option("-o", "--output", metavar="FILE", help="Write here (atomically) instead of stdout.")
def convert(file: str, to: str, from_: str | None, output: str | None) -> None:
    """Convert a tree (.bt, BT.CPP .xml or kbt .json) to another form.

    The mapping keeps what the tree does tick for tick: seqm is BT.CPP's
    Sequence, selm Fallback, comparisons and set are ScriptCondition and
    Script over blackboard keys named as kbt's entries; mf/ml/mr, the paper's
    repeat and probm are custom nodes declared in the TreeNodesModel. XML
    that has no kbt equivalent (SequenceWithMemory, BT.CPP's Repeat, ...) is
    an error at its line and column.
    """
    from kbt.convert import from_btcpp, from_json, sniff, to_btcpp, to_json
    from kbt.format import format_tree
    from kbt.parse import parse_tree

    source, text = read_text(file)
    fmt = {"btcpp": "xml"}.get(from_, from_)
    if fmt is None:
        suffix = file[file.rfind("."):].lower() if "." in file else ""
        fmt = SUFFIX.get(suffix) or sniff(text)
    if fmt == "xml":
        tree = from_btcpp(text, source)
    elif fmt == "json":
        tree = from_json(text, source)
    else:
        tree = parse_tree(text, source)
    out = {"btcpp": to_btcpp, "json": to_json, "bt": format_tree}[to](tree)
    write_output(output, out)

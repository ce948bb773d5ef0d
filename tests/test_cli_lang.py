"""kbt fmt and kbt show, through the real command line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from kbt.format import format_tree
from kbt.parse import parse_tree

ROOT = Path(__file__).resolve().parent.parent
TREES = ROOT / "trees"


def kbt(*args: str, stdin: str | bytes | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    data = stdin.encode() if isinstance(stdin, str) else stdin
    return subprocess.run([sys.executable, "-m", "kbt", *args], input=data, capture_output=True,
                          env=env, cwd=cwd or ROOT, timeout=120, check=False)


def test_fmt_prints_canonical_form_from_stdin():
    res = kbt("fmt", "-", stdin="seqm(mf(),ifge(Δdist_food,0))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.decode() == "seqm2(\n    mf(),\n    ifgecon(delta_dist_food, 0.0))\n"
    res = kbt("fmt", "--compact", "-", stdin="seqm(mf(),ifge(Δdist_food,0))")
    assert res.stdout.decode() == "seqm2(mf(), ifgecon(delta_dist_food, 0.0))\n"


def test_bad_input_is_one_located_error_exit_2_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.bt"
    bad.write_text("selm2(\n    mf(),\n    seqm3(ml(), mr()))\n")
    for cmd in (("fmt", str(bad)), ("show", str(bad)), ("fmt", "--check", str(bad))):
        res = kbt(*cmd)
        err = res.stderr.decode()
        assert res.returncode == 2
        assert err.startswith(f"{bad}:3:5: seqm3 takes 3 children, got 2")
        assert "Traceback" not in err and res.stdout == b""


@pytest.mark.parametrize("content", [b"", b"\xff\xfe\x00garbage", b"seqm2(mf(), ", b"(" * 10000])
def test_unreadable_tree_files_exit_2(tmp_path, content):
    path = tmp_path / "t.bt"
    path.write_bytes(content)
    res = kbt("fmt", str(path))
    assert res.returncode == 2
    assert res.stderr.decode().startswith(f"{path}:1:")
    assert b"Traceback" not in res.stderr


def test_missing_file_and_bad_options_exit_2(tmp_path):
    res = kbt("fmt", str(tmp_path / "nope.bt"))
    assert res.returncode == 2 and "no such file" in res.stderr.decode()
    res = kbt("fmt", "--check", "--write", str(TREES / "forward.bt"))
    assert res.returncode == 2 and "choose one" in res.stderr.decode()
    res = kbt("fmt", "--no-such-option", "x")
    assert res.returncode == 2 and b"Traceback" not in res.stderr


def test_check_exits_1_on_non_canonical_and_0_on_canonical(tmp_path):
    ugly = tmp_path / "ugly.bt"
    ugly.write_text("seqm2(mf(),ml())\n")
    res = kbt("fmt", "--check", str(TREES / "forward.bt"), str(ugly))
    assert res.returncode == 1
    assert "ugly.bt: not in canonical form" in res.stderr.decode()
    assert kbt("fmt", "--check", *map(str, sorted(TREES.glob("*.bt")))).returncode == 0


def test_write_rewrites_in_place_keeping_the_header(tmp_path):
    path = tmp_path / "t.bt"
    path.write_text("# my controller\n# second line\n\nseqm(mf(),ml())\n")
    res = kbt("fmt", "--write", str(path))
    assert res.returncode == 0, res.stderr
    assert path.read_text() == "# my controller\n# second line\nseqm2(\n    mf(),\n    ml())\n"
    assert kbt("fmt", "--check", str(path)).returncode == 0
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_write_refuses_to_drop_comments_inside_a_tree(tmp_path):
    path = tmp_path / "t.bt"
    original = "seqm2(mf(), # go\n ml())\n"
    path.write_text(original)
    res = kbt("fmt", "--write", str(path))
    assert res.returncode == 2 and f"{path}:1: comments inside the tree" in res.stderr.decode()
    assert path.read_text() == original
    assert kbt("fmt", "--write", "--drop-comments", str(path)).returncode == 0
    assert parse_tree(path.read_text()) == parse_tree(original)
    assert "#" not in path.read_text()


def test_show_draws_every_node():
    from kbt.nodes import node_name, walk

    tree = parse_tree((TREES / "paper_fig5.bt").read_text())
    res = kbt("show", str(TREES / "paper_fig5.bt"))
    lines = res.stdout.decode().splitlines()
    assert res.returncode == 0
    assert len(lines) == sum(1 for _ in walk(tree))
    names = [node_name(n) for n in walk(tree)]
    assert [ln.lstrip("│├└─ ").split("(")[0].split(" ")[0] for ln in lines] == names


def test_show_dot_is_a_graph_with_one_box_or_ellipse_per_node():
    tree = parse_tree((TREES / "paper_fig5.bt").read_text())
    res = kbt("show", "--dot", str(TREES / "paper_fig5.bt"))
    dot = res.stdout.decode()
    assert dot.startswith("digraph") and dot.rstrip().endswith("}")
    from kbt.nodes import count_nodes

    assert dot.count("shape=") == count_nodes(tree)
    assert dot.count("->") == count_nodes(tree) - 1


def test_help_documents_exit_codes_and_every_command():
    res = kbt("--help")
    text = res.stdout.decode()
    assert res.returncode == 0 and "2 bad input" in text
    from kbt.cli import COMMANDS

    for name in COMMANDS:
        assert name in text, f"command {name} is missing from kbt --help"


@pytest.mark.parametrize("args", [["fmt", "-"], ["fmt", "--compact", "-"], ["simplify", "-"],
                                  ["size", "--json", "-"],
                                  ["compile", "-"], ["show", "-"], ["show", "--dot", "-"]])
def test_output_to_a_closed_pipe_is_not_an_error(args):
    # `kbt fmt big.bt | head -1` must not print a traceback.  The reader is gone
    # before kbt writes a byte (its end of the pipe is closed), so every write
    # breaks the pipe -- `| head -c 1` on a short output never did.
    text = format_tree(parse_tree("seqm2(mf(), ml())"))
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "kbt", *args], input=text.encode(), stdout=write,
                              stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT,
                              timeout=60, check=False)
    finally:
        os.close(write)
    assert proc.stderr == b"" and proc.returncode == 0, (proc.returncode, proc.stderr.decode())
    # the same command into a live pipe does write (so the test above did write into the closed one)
    live = subprocess.run([sys.executable, "-m", "kbt", *args], input=text.encode(), capture_output=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT, timeout=60, check=False)
    assert live.returncode == 0 and live.stdout


def test_unwritable_outputs_are_one_line_errors(tmp_path):
    from kbt.errors import UsageError
    from kbt.io import write_atomic

    with pytest.raises(UsageError, match="cannot write"):
        write_atomic(tmp_path / "missing" / "x.bt", "mf()\n")
    with pytest.raises(UsageError, match="is a directory"):
        write_atomic(tmp_path, "mf()\n")


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    import kbt.io as kio

    target = tmp_path / "keep.bt"
    target.write_text("old\n")

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(kio.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        kio.write_atomic(target, "new\n")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.bt"]

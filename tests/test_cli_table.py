"""kbt's own table renderer (kbt.cli.table) prints exactly what rich prints, or defers to rich.

rich is the oracle: the same Table (title and caption as literal Text, columns left or right
justified) printed on a plain console of the same width.
"""

from __future__ import annotations

import io
import json
import os
import random
import subprocess
import sys

import pytest
from rich.console import Console
from rich.table import Table
from rich.text import Text

from kbt.cli import table as kt


@pytest.fixture(scope="module")
def short_world(tmp_path_factory):
    p = tmp_path_factory.mktemp("world") / "short.toml"
    p.write_text("test_length = 10\n")
    return str(p)


def _rich(title, caption, headers, right, rows, width, *, literal=True) -> str:
    out = io.StringIO()
    console = Console(file=out, width=width, force_terminal=False, force_jupyter=False, legacy_windows=False)
    if literal:
        t = Table(title=Text(title, style="table.title"), caption=Text(caption, style="table.caption"))
    else:  # as kbt sim built it before: plain strings, read as markup
        t = Table(title=title, caption=caption)
    for h, r in zip(headers, right):
        t.add_column(h, justify="right" if r else "left")
    for row in rows:
        t.add_row(*row)
    console.print(t)
    return out.getvalue()


_ALPHABET = "abcxyz019 ./-_():[]#~"


def _text(rng: random.Random, longest: int) -> str:
    kind = rng.randrange(4)
    if kind == 0:  # words and runs of blanks
        return "".join(rng.choice(["a", "bb", "ccc ", " ", "   ", "word", "x" * rng.randint(1, 30), ".", ": "])
                       for _ in range(rng.randint(1, longest // 3 + 1)))
    if kind == 1:  # one long word (a path), cut across lines
        return "/".join("d" * rng.randint(1, 12) for _ in range(rng.randint(1, 12))) + ".bt: 10 runs, seed 0"
    return "".join(rng.choice(_ALPHABET) for _ in range(rng.randint(1, longest)))


def _cell(rng: random.Random) -> str:
    return rng.choice([f"{rng.uniform(-1e4, 1e6):.{rng.randint(0, 5)}f}", "nan", "inf", "-inf", "fitness", "",
                       "x" * rng.randint(1, 20), "a b  c"])


def test_random_tables_are_rich_s_lines():
    rng = random.Random(5)
    compared = 0
    for _ in range(700):
        n = rng.randint(1, 9)
        headers = [rng.choice(["", "mean", "q1", "median", "a long header", "x" * rng.randint(1, 12)]) for _ in range(n)]
        right = [rng.random() < 0.6 for _ in range(n)]
        rows = [[_cell(rng) for _ in range(n)] for _ in range(rng.randint(0, 4))]
        title, caption = _text(rng, 150), _text(rng, 200)
        width = rng.choice([rng.randint(1, 40), rng.randint(40, 120), rng.randint(120, 300)])
        ours = kt.render(title, caption, headers, right, rows, width)
        want = _rich(title, caption, headers, right, rows, width)
        if ours is None:  # deferred to rich: only for a table wider than the console
            assert len(want.splitlines()[0 if not title else -1]) > 0
            assert sum(max(len(c) for c in col) + 2 for col in zip(headers, *rows)) + n + 1 > width
            continue
        compared += 1
        assert ours == want, (title, caption, headers, rows, width)
    assert compared > 350


@pytest.mark.parametrize("width", [74, 75, 76, 80, 100, 133, 200])
@pytest.mark.parametrize("name", ["trees/paper_fig5.bt", "a b.bt", "x" * 90 + ".bt", "-",
                                  "runs/islands25/lineage00/generation_0200/best.bt", "  lead  and  trail  .bt   "])
def test_kbt_sims_table_is_rich_s_for_ordinary_names(name, width):
    from kbt.sim.report import STATS

    headers, right = ["", *STATS], [False, *(True for _ in STATS)]
    rows = [["fitness", *["0.0900"] * 7], ["food", *["27.0"] * 6, "12345.5"], ["pickups", *["39.4"] * 7]]
    title = f"{name}: 200 runs, seed 12"
    caption = ("food = items delivered to the nest; fitness = k x food / food_max, k = 0.815 (r_usage 0.192), "
               "food_max = 300")
    ours = kt.render(title, caption, headers, right, rows, width)
    if width == 74:  # the table is 76 wide: rich shrinks it, kbt leaves it to rich
        assert ours is None
        return
    assert ours == _rich(title, caption, headers, right, rows, width, literal=False)  # also what kbt printed before


def test_text_rich_would_measure_or_restyle_is_left_to_rich():
    row = [["fitness", "0.1"]]
    assert kt.render("ünïcode.bt", "c", ["", "mean"], [False, True], row, 80) is None
    assert kt.render("tab\there.bt", "c", ["", "mean"], [False, True], row, 80) is None
    assert kt.render("t", "c", ["", "mean"], [False, True], [["[bold]x", "1"]], 80) is None  # markup in a cell
    assert kt.render("t", "c", ["", "mean"], [False, True], [["a:smile:b", "1"]], 80) is None  # an emoji code
    assert "a:smile:b" not in _rich("t", "c", ["", "mean"], [False, True], [["a:smile:b", "1"]], 80)
    assert kt.render("t", "c", ["", "mean"], [False, True], [["x", "1", "2"]], 80) is None  # a row too long
    assert kt.render("t", "c", ["", "mean"], [False, True], row, None) is None
    assert kt.render("t", "c", ["", "mean"], [False, True], row, 80) is not None


@pytest.mark.parametrize(("title", "caption"), [("", ""), ("", "a caption"), ("a title", "")])
def test_no_title_or_no_caption_is_no_line(title, caption):
    args = (title, caption, ["", "mean"], [False, True], [["fitness", "0.5"]])
    assert kt.render(*args, 40) == _rich(*args, 40)


def test_notebooks_and_windows_are_left_to_rich(monkeypatch):
    import builtins

    monkeypatch.setattr(sys, "stdout", _Stream(False, "utf-8"))
    assert kt.plain_stdout()
    monkeypatch.setattr(sys, "platform", "win32")
    assert not kt.plain_stdout()
    monkeypatch.undo()
    monkeypatch.setattr(sys, "stdout", _Stream(False, "utf-8"))
    monkeypatch.setattr(builtins, "get_ipython", lambda: None, raising=False)
    assert not kt.plain_stdout()


class _Stream(io.StringIO):
    def __init__(self, tty: bool, encoding: str | None):
        super().__init__()
        self._tty, self._encoding = tty, encoding

    def isatty(self) -> bool:
        return self._tty

    @property
    def encoding(self):
        return self._encoding


@pytest.mark.parametrize("tty", [False, True])
@pytest.mark.parametrize("encoding", ["utf-8", "UTF-8", "utf8", "ascii", "latin-1", None])
@pytest.mark.parametrize("env", [{}, {"FORCE_COLOR": "1"}, {"FORCE_COLOR": ""}, {"TTY_COMPATIBLE": "0"},
                                 {"TTY_COMPATIBLE": "1"}, {"TTY_COMPATIBLE": "0", "FORCE_COLOR": "1"},
                                 {"TTY_COMPATIBLE": "2", "FORCE_COLOR": "1"}, {"NO_COLOR": "1"}, {"TERM": "dumb"}],
                         ids=lambda e: ",".join(f"{k}={v}" for k, v in e.items()) or "none")
def test_plain_stdout_is_rich_s_judgement(monkeypatch, tty, encoding, env):
    for k in ("FORCE_COLOR", "TTY_COMPATIBLE", "NO_COLOR", "TERM"):
        monkeypatch.delenv(k, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    stream = _Stream(tty, encoding)
    monkeypatch.setattr(sys, "stdout", stream)
    console = Console(force_jupyter=False)  # on sys.stdout, as kbt's stdout_console
    rich_plain = not console.is_terminal and console.encoding.startswith("utf")
    assert kt.plain_stdout() == rich_plain


class _Bare:  # a stream with neither isatty nor encoding
    def write(self, s):
        return len(s)

    def flush(self):
        pass


class _Closed(_Stream):
    def isatty(self):
        raise ValueError("I/O operation on closed file")


@pytest.mark.parametrize("stream", [_Bare(), _Closed(False, "utf-8")], ids=["bare", "closed"])
def test_a_stream_without_isatty_is_plain_as_for_rich(monkeypatch, stream):
    for k in ("FORCE_COLOR", "TTY_COMPATIBLE"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(sys, "stdout", stream)
    console = Console(force_jupyter=False)
    assert not console.is_terminal and console.encoding.startswith("utf")  # rich: plain text
    assert kt.plain_stdout() is True


# terminal sizes per fd (None: not a terminal); rich asks stdin, stdout, stderr in turn
_TERMINALS = [{}, {0: (120, 40)}, {1: (57, 20)}, {2: (200, 50)}, {1: (90, 30), 2: (70, 30)}, {0: (0, 0), 1: (99, 9)}]


@pytest.mark.parametrize("terminals", _TERMINALS, ids=str)
@pytest.mark.parametrize("columns", [None, "0", "1", "57", "80", "250", "abc", "-3", "", "\u0663"])
def test_console_width_is_rich_s(monkeypatch, columns, terminals):
    def get_terminal_size(fd=1):
        if fd not in terminals:
            raise OSError(25, "Inappropriate ioctl for device")
        return os.terminal_size(terminals[fd])

    monkeypatch.setattr(os, "get_terminal_size", get_terminal_size)
    monkeypatch.delenv("LINES", raising=False)
    if columns is None:
        monkeypatch.delenv("COLUMNS", raising=False)
    else:
        monkeypatch.setenv("COLUMNS", columns)
    assert kt.console_width() == Console(force_jupyter=False, legacy_windows=False).width


@pytest.mark.parametrize(("name", "columns"), [("paper_fig5.bt", "80"), ("a b [draft].bt", "120"),
                                               ("x" * 70 + ".bt", "76"), ("paper_fig5.bt", "60")])
def test_kbt_sim_prints_rich_s_table(tmp_path, short_world, name, columns):
    # end to end: `kbt sim`'s table is the one rich draws from `kbt sim --json`'s numbers
    import shutil

    from kbt.sim.report import STATS

    tree = tmp_path / name
    shutil.copy("trees/paper_fig5.bt", tree)
    env = {**os.environ, "COLUMNS": columns}
    env.pop("FORCE_COLOR", None)
    env.pop("TTY_COMPATIBLE", None)
    args = [sys.executable, "-m", "kbt", "sim", name, "--runs", "3", "--world", str(short_world)]
    table = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, check=True, timeout=120)
    rep = json.loads(subprocess.run([*args, "--json"], cwd=tmp_path, env=env, capture_output=True, text=True,
                                    check=True, timeout=120).stdout)
    rows = [["fitness", *(f"{rep['fitness'][s]:.4f}" for s in STATS)],
            ["food", *(f"{rep['food'][s]:.1f}" for s in STATS)],
            ["pickups", *(f"{rep['pickups'][s]:.1f}" for s in STATS)]]
    title = f"{name}: 3 runs, seed 0"
    caption = (f"food = items delivered to the nest; fitness = k x food / food_max, k = {rep['k']:.3g} (r_usage "
               f"{rep['r_usage']:.3f}), food_max = {rep['food_max']:g}")
    assert table.stdout == _rich(title, caption, ["", *STATS], [False, *(True for _ in STATS)], rows, int(columns))


@pytest.mark.parametrize("force_color", [None, "1"], ids=["plain", "terminal"])
def test_a_file_name_is_printed_as_it_is_not_read_as_markup(tmp_path, short_world, force_color):
    # rich read the title as markup: `x[/]y.bt` was a MarkupError traceback, `[draft].bt` lost its brackets
    import shutil

    (tmp_path / "x[").mkdir()
    shutil.copy("trees/paper_fig5.bt", tmp_path / "x[" / "]y :smile: [b].bt")
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "TTY_COMPATIBLE", "NO_COLOR")}
    if force_color:
        env["FORCE_COLOR"] = force_color
    r = subprocess.run([sys.executable, "-m", "kbt", "sim", "x[/]y :smile: [b].bt", "--runs", "2", "--world",
                        short_world], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-500:]
    assert "x[/]y :smile: [b].bt: 2 runs, seed 0" in r.stdout


_BLANKS = [" ", "\t", "\n", "\r", "\x0b", "\x0c", "\x1c", "\x85", "\xa0", "\u2003", "\u3000"]


def _random_texts():
    rng = random.Random(5)
    alphabet = [*_BLANKS, "a", "b", "~", "[", "é", "\x00", "\x7f", "\u200b", "x"]
    yield from ["", " ", "   ", "a", " a", "a ", "  a  b  ", "ab cd\t\nef"]
    for _ in range(400):
        yield "".join(rng.choice(alphabet) for _ in range(rng.randrange(0, 14)))


def test_words_are_the_regular_expression_s_matches():
    # the oracle: the regular expression _words replaces (for any text, not just the printable ones it gets)
    import re

    for text in _random_texts():
        assert list(kt._words(text)) == [(m.start(), m.group()) for m in re.finditer(r"\s*\S+\s*", text)], repr(text)


def test_printable_is_the_ascii_range_space_to_tilde():
    import re

    for text in [*_random_texts(), *(chr(c) for c in range(300))]:
        assert kt._printable(text) == bool(re.fullmatch(r"[ -~]*", text)), repr(text)

"""kbt's errors: one small hierarchy, each error a place and a message.

The command line turns a `KbtError` into its message on stderr and the
error's `exit_code`; no traceback reaches a user.
"""

from __future__ import annotations

from .fastclass import dataclass

EXIT_BAD_INPUT = 2


class KbtError(Exception):
    """An error the user can fix; `str(err)` is what they see."""

    exit_code = EXIT_BAD_INPUT


class UsageError(KbtError):
    """A bad argument, option value or file."""


@dataclass(frozen=True)
class Problem:
    """One problem at one place in a source text (1-based line and column)."""

    line: int
    col: int
    message: str


class TreeError(KbtError):
    """A tree text that does not parse or does not validate: every problem found."""

    def __init__(self, source: str, text: str, problems: list[Problem]):
        self.source = source
        self.text = text
        self.problems = sorted(problems, key=lambda p: (p.line, p.col))
        super().__init__(self.render())

    def render(self) -> str:
        from .lines import split_lines

        lines = split_lines(self.text)
        out = []
        for p in self.problems:
            out.append(f"{self.source}:{p.line}:{p.col}: {p.message}")
            if 1 <= p.line <= len(lines):
                src = "".join(c if c.isprintable() else "?" for c in lines[p.line - 1].expandtabs(1))
                if len(src) > 200:  # keep the caret's neighbourhood readable
                    start = max(0, p.col - 100)
                    src, col = src[start : start + 200], p.col - start
                else:
                    col = p.col
                out.append(f"    {src}")
                out.append("    " + " " * (col - 1) + "^")
        return "\n".join(out)


class StreamError(KbtError):
    """Standard input or output is closed or cannot be written (a full disk, `>&-`)."""


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C (temporary files are removed, workers stopped), exit 143."""

    exit_code = 143

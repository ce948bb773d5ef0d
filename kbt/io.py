"""Reading tree files and writing outputs atomically."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from .errors import Problem, TreeError, UsageError
from .nodes import Node
from .parse import parse_tree


def read_text(path: str) -> tuple[str, str]:
    """(source name, text) of a tree file, or of stdin for '-'.

    Bytes that are not UTF-8 are an error at their line and column.
    """
    if path == "-":
        data, source = sys.stdin.buffer.read(), "<stdin>"
    else:
        source = path
        try:
            data = Path(path).read_bytes()
        except FileNotFoundError:
            raise UsageError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise UsageError(f"{path}: is a directory, not a tree file") from None
        except OSError as err:
            raise UsageError(f"{path}: cannot read: {err.strerror}") from None
    try:
        return source, data.decode("utf-8")
    except UnicodeDecodeError as err:
        good = data[: err.start].decode("utf-8")
        line = good.count("\n") + 1
        col = len(good) - (good.rfind("\n") + 1) + 1
        text = good + data[err.start :].decode("utf-8", errors="replace")
        raise TreeError(source, text, [Problem(line, col, f"not UTF-8 text: byte 0x{data[err.start]:02x}")]) from None


def read_file(path: str | os.PathLike, missing: str | None = None) -> str:
    """The text of a UTF-8 file that is not a tree (a world, a checkpoint, a history).

    Every way of failing is one UsageError line naming the file; `missing`
    replaces the message for a file that does not exist.
    """
    try:
        return Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise UsageError(missing or f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory, not a file") from None
    except UnicodeDecodeError as err:
        raise UsageError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise UsageError(f"{path}: cannot read: {err.strerror}") from None


def read_tree(path: str) -> Node:
    """Parse and validate the tree in `path` ('-' for stdin)."""
    source, text = read_text(path)
    return parse_tree(text, source)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write `data` to `path` via a temporary file in the same folder and a rename.

    An interrupted write leaves either the old file or the new one, never a
    truncated mixture.
    """
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    if path.is_dir():
        raise UsageError(f"{path}: is a directory, cannot write a file there")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    except OSError as err:
        raise UsageError(f"{path}: cannot write: {err.strerror}") from None
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": ""})) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        else:
            os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as err:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(err, OSError):
            raise UsageError(f"{path}: cannot write: {err.strerror}") from None
        raise


def write_output(path: str | None, data: str | bytes) -> None:
    """Write to a file atomically, or to stdout for None or '-'."""
    if path is None or path == "-":
        if isinstance(data, bytes):
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        else:
            sys.stdout.write(data)
            sys.stdout.flush()
    else:
        write_atomic(path, data)

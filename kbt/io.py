"""Reading tree files and writing outputs atomically."""

from __future__ import annotations

import os
import sys

from .errors import Problem, TreeError, UsageError
from .nodes import Node

TYPE_CHECKING = False  # (typing itself is 4 ms of a plain `kbt sim`'s start-up)
if TYPE_CHECKING:
    from pathlib import Path

# pathlib and tempfile (with urllib.parse, shutil, random, ...: a tenth of a plain `kbt sim`'s start-up)
# are imported where a file is written, not to read a tree.


def _read_bytes(path: str | os.PathLike) -> bytes:
    """Path(path).read_bytes(), without importing pathlib when the path opens as it is written."""
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError:
        pass
    # pathlib reads "x/", "x/." and "" as "x" and ".": its own reading then, and its own errors
    from pathlib import Path

    return Path(path).read_bytes()


def read_text(path: str) -> tuple[str, str]:
    """(source name, text) of a tree file, or of stdin for '-'.

    Bytes that are not UTF-8 are an error at their line and column.
    """
    if path == "-":
        data, source = sys.stdin.buffer.read(), "<stdin>"
    else:
        source = path
        try:
            data = _read_bytes(path)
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
        text = _read_bytes(path).decode("utf-8")
        return text.removeprefix("\ufeff")  # a byte-order mark is not content
    except FileNotFoundError:
        raise UsageError(missing or f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory, not a file") from None
    except UnicodeDecodeError as err:
        raise UsageError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise UsageError(f"{path}: cannot read: {err.strerror}") from None


def read_tree(path: str) -> Node:
    """Parse and validate the tree in `path` ('-' for stdin).

    A text read before comes from kbt's tree cache (kbt.treecache), without importing the parser.
    """
    from . import treecache

    source, text = read_text(path)
    node = treecache.load(text)
    if node is None:
        from .parse import parse_tree

        node = parse_tree(text, source)
        treecache.store(text, node)
    return node


def _target(path: str | os.PathLike) -> Path:
    """Where writing `path` lands: through symbolic links to their final target."""
    from pathlib import Path

    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def check_writable(path: str | os.PathLike, *, in_place: bool = False) -> Path:
    """Refuse (UsageError) now what `write_atomic(path)` would refuse later; the path it will write.

    For outputs that take long to compute: the user learns at once, not after the work.
    """
    target = _target(path)
    shown = str(path)
    if target.is_dir():
        raise UsageError(f"{shown}: is a directory, cannot write a file there")
    folder = target.parent
    if not folder.is_dir():
        raise UsageError(f"{shown}: cannot write: no such folder {folder}")
    if target.exists():
        st = target.stat()
        if not st.st_mode & 0o222 or not os.access(target, os.W_OK):  # (root may write anything: ask the mode)
            raise UsageError(f"{shown}: cannot write: the file is read-only")
        if in_place and st.st_nlink > 1:
            raise UsageError(f"{shown}: cannot write: the file has {st.st_nlink} hard links, and rewriting it "
                             "would split them (copy it to a file of its own first)")
    import tempfile

    try:  # the only sure test of a folder: create a file in it
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise UsageError(f"{shown}: cannot write into {folder}: {err.strerror}") from None
    return target


def write_atomic(path: str | os.PathLike, data: str | bytes, *, in_place: bool = False) -> None:
    """Write `data` to `path` via a temporary file in the same folder and a rename.

    An interrupted write (an error, Ctrl-C, SIGTERM) leaves either the old
    file or the new one, never a truncated mixture, and no temporary file.
    A symbolic link is written through (its target is replaced, the link
    kept); an existing file keeps its mode, and a read-only one is refused.
    `in_place` (rewriting a user's file, fmt --write) also refuses a file
    with several hard links.
    """
    shown = path
    path = check_writable(path, in_place=in_place)
    mode = "wb" if isinstance(data, bytes) else "w"
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise UsageError(f"{shown}: cannot write: {err.strerror}") from None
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
            raise UsageError(f"{shown}: cannot write: {err.strerror}") from None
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

"""Parsed trees, cached by their text: re-reading an unchanged tree file needs neither lark nor a parse.

`kbt sim tree.bt` run again and again (scripts, evolution drivers, a user's edit-run loop) read the
same text each time; importing lark and loading its parser is most of what reading a tree costs.
An entry holds the tree `kbt.parse.parse_tree` returned for a text, and is used only for exactly
that text: its name is a hash of the text and of everything the parse depends on (the grammar,
the sources of kbt's parser and node modules, lark's version, Python's version).  So an entry is
never stale: any change to those makes a new name, and old entries are pruned.  Only trees that
parsed are cached; an error always comes from the real parser, with its file:line:col.  Entries
are marshal data (`_encode`; with the tree's C memory image, for `kbt sim`), not pickles: marshal is built in, where loading _pickle costs a
start-up about a millisecond; reading one makes only kbt.nodes' dataclasses and enums.

Entries are written to a temporary file and moved into place (concurrent processes see a whole
entry or none); an entry that cannot be read, or holds anything but kbt's nodes, is a miss and is
parsed again; an unwritable cache only costs the time.  Set KBT_TREE_CACHE=0 to bypass it.
"""

from __future__ import annotations

import enum
import functools
import marshal
import os
import sys

from .cache import cache_folder, find_spec, remembered_digest, sha256
from .nodes import Node

TYPE_CHECKING = False
if TYPE_CHECKING:
    from pathlib import Path

FORMAT = 2  # of the entries: bump on any change to what they hold
KEEP = 256  # entries left after pruning...
PRUNE_AT = 512  # ...which happens when a new entry makes this many
# What a parse's result depends on, besides the grammar and lark (kbt/parse.py imports these).
_SOURCES = ("parse.py", "nodes.py", "lines.py", "format.py", "errors.py", "treecache.py", "fastclass.py",
            "encode.py")  # (encode.py: an entry also holds the tree's C memory image)


def grammar_path() -> Path:
    """Where the grammar is (grammar_file()), as a Path."""
    from pathlib import Path

    return Path(grammar_file())


def grammar_file() -> str:
    """Where the grammar is: inside an installed wheel, else in the source tree.

    The one place that resolves it.  Wheels map `grammars/kbt.lark` to
    `kbt/grammars/kbt.lark` at build time (pyproject.toml).  (By os.path, beside this file: kbt is
    installed as files, and importlib.resources with pathlib and zipfile is 10 ms of a `kbt sim`'s start.)
    """
    installed = os.path.join(os.path.dirname(__file__), "grammars", "kbt.lark")
    if os.path.isfile(installed):
        return installed
    return os.path.join(os.path.dirname(os.path.dirname(os.path.realpath(__file__))), "grammars", "kbt.lark")


def _lark_init() -> bytes:
    """lark's __init__.py (it holds lark's version), found without importing lark."""
    spec = find_spec("lark")
    if spec is None or not spec.origin:
        raise OSError("lark is not installed")
    with open(spec.origin, "rb") as f:
        return f.read()


@functools.cache
def _salt() -> bytes | None:
    """A hash of everything but the text that a parse depends on; None if some of it cannot be read."""
    here = os.path.dirname(os.path.realpath(__file__))
    files = [os.path.join(here, name) for name in _SOURCES]
    try:
        files.append(grammar_file())

        def digest() -> str:
            h = sha256()
            for path in files:
                with open(path, "rb") as f:
                    h.update(f"{os.path.basename(path)}\0".encode() + f.read() + b"\0")
            return h.hexdigest()

        # kbt's sources and the grammar, remembered by their stat (kbt.cache): a start need not read and hash them
        sources = remembered_digest(files, "kbt tree cache sources", digest)
        h = sha256(f"kbt tree cache {FORMAT}\0{sys.version}\0{sys.implementation.cache_tag}\0{sources}\0".encode())
        h.update(_lark_init())
    except OSError:
        return None
    return h.digest()


def _folder() -> str:
    return os.path.join(cache_folder(), "trees")


def entry_path(text: str) -> Path | None:
    """Where the entry for `text` is (or would be); None when the cache is off or cannot be keyed."""
    entry = _entry(text)
    if entry is None:
        return None
    from pathlib import Path

    return Path(entry)


def _entry(text: str) -> str | None:
    """entry_path(text) as a string (kbt's start reads it without pathlib)."""
    if os.environ.get("KBT_TREE_CACHE", "1") == "0":
        return None
    salt = _salt()
    if salt is None:
        return None
    key = sha256(salt + text.encode("utf-8", "surrogatepass")).hexdigest()
    return os.path.join(_folder(), f"{key[:32]}.marshal")


def _encode(obj: object) -> object:
    """`obj` (a tree, or one of its fields' values) as marshal can write it; TypeError for anything else.

    A node is the list [class name, field values...], an enum member [class name, value] (lists
    appear nowhere else), a tuple the tuple of its items encoded; None, bools, ints, floats and strings
    are themselves."""
    kind = type(obj)
    if kind in _PLAIN:
        return obj
    if kind is tuple:
        return tuple(_encode(x) for x in obj)
    from . import nodes

    if getattr(nodes, kind.__name__, None) is kind:
        fields = getattr(kind, "__dataclass_fields__", None)
        if fields is not None:
            return [kind.__name__, *(_encode(getattr(obj, f)) for f in fields)]
        if isinstance(obj, enum.Enum):
            return [kind.__name__, obj.value]
    raise TypeError(f"not a tree's value: {kind.__name__}")


_PLAIN = frozenset((type(None), bool, int, float, str))


def _decoder():
    """The inverse of `_encode`: nodes made as unpickling makes a slotted frozen dataclass (a bare
    instance, each field set with object.__setattr__), enum members as Class(value); a class that
    is not one of kbt.nodes' dataclasses or enums, or a wrong field count, raises ValueError."""
    from . import nodes

    plain = _PLAIN
    new, setattr_ = object.__new__, object.__setattr__
    classes: dict[str, tuple] = {}

    def cls_of(name: object) -> tuple:
        hit = classes.get(name) if type(name) is str else None
        if hit is None:
            obj = getattr(nodes, name, None) if type(name) is str else None
            if not isinstance(obj, type) or obj.__module__ != "kbt.nodes":
                raise ValueError(f"not a kbt node: {name!r}")
            fields = getattr(obj, "__dataclass_fields__", None)
            if fields is not None:
                hit = (obj, tuple(fields))
            elif issubclass(obj, enum.Enum):
                hit = (obj, None)
            else:
                raise ValueError(f"not a kbt node: {name!r}")
            classes[name] = hit
        return hit

    def decode(x: object) -> object:
        kind = type(x)
        if kind is tuple:
            return tuple(decode(v) for v in x)
        if kind is list:
            if not x:
                raise ValueError("an empty list")
            cls, names = cls_of(x[0])
            if names is None:
                if len(x) != 2:
                    raise ValueError("an enum member is [class, value]")
                return cls(x[1])
            if len(x) != len(names) + 1:
                raise ValueError(f"{x[0]}: {len(x) - 1} fields, not {len(names)}")
            obj = new(cls)
            for name, v in zip(names, x[1:]):
                setattr_(obj, name, decode(v))
            return obj
        if kind in plain:
            return x
        raise ValueError(f"not a tree's value: {kind.__name__}")

    return decode


def load(text: str) -> Node | None:
    """The cached tree of `text`, or None (no entry, an unreadable or foreign one, or the cache off).

    Its C memory image, kept in the entry, is then `image_of(tree)`."""
    path = _entry(text)
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            tree, image = marshal.loads(f.read())
        node = _decoder()(tree)
    except Exception:  # noqa: BLE001 (missing, truncated, garbage: parse again)
        return None
    if not isinstance(node, Node) or not _is_image(image):
        return None
    if image is not None:
        _images[id(node)] = (node, image)  # (the node kept alive: its id stays its own)
    try:  # (not contextlib.suppress: contextlib is 1 ms of a plain `kbt sim`'s start-up)
        os.utime(path)  # recently used: pruned last
    except OSError:
        pass
    return node


# Trees read from the cache -> (the tree, (its memory image, its probm offsets -> draw keys)), by identity:
# an equal tree may have other probm tags, hence other draw keys.
_images: dict[int, tuple[Node, tuple[bytes, dict[int, int]]]] = {}


def image_of(tree: Node) -> tuple[bytes, dict[int, int]] | None:
    """kbt.encode's `encode(tree)` and `probm_offsets(tree)`, as the cache entry `tree` was read from
    holds them; None for any other tree (or one without an image)."""
    hit = _images.get(id(tree))
    return hit[1] if hit is not None and hit[0] is tree else None


def _image(node: Node) -> tuple[bytes, dict[int, int]] | None:
    from .encode import encode, probm_offsets

    try:
        return encode(node), probm_offsets(node)
    except Exception:  # noqa: BLE001 (ImageError, or any other: raised again where the image is wanted)
        return None


def _is_image(image: object) -> bool:
    if image is None:
        return True
    if type(image) is not tuple or len(image) != 2 or type(image[0]) is not bytes or type(image[1]) is not dict:
        return False
    return all(type(k) is int and type(v) is int for k, v in image[1].items())


def store(text: str, node: Node) -> None:
    """Keep `node` as the tree of `text` (atomically; errors are ignored: the cache is only a saving)."""
    path = _entry(text)
    if path is None:
        return
    import tempfile

    try:
        data = marshal.dumps((_encode(node), _image(node)))
    except (RecursionError, TypeError, ValueError):
        return
    tmp = None
    try:
        folder = os.path.dirname(path)
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".tmp", dir=folder)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
        tmp = None
        _prune(folder)
    except OSError:
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _prune(folder: str) -> None:
    """Past PRUNE_AT entries, remove all but the KEEP most recently used."""
    with os.scandir(folder) as it:
        found = [e for e in it if e.name.endswith((".marshal", ".pickle"))]  # (.pickle: the entries before FORMAT 2)
    if len(found) < PRUNE_AT:
        return
    dated = []
    for e in found:
        try:
            dated.append((e.stat().st_mtime, e.path))
        except OSError:
            pass
    dated.sort(reverse=True)
    for _, p in dated[KEEP:]:
        try:
            os.unlink(p)
        except OSError:  # (another process may have removed it)
            pass

"""The kbt command line: a thin adapter over the library.

Each command lives in its own module and is imported only when used, so
`kbt fmt` does not pay for loading the simulator.

Exit codes, for every command:
  0  success
  1  a check failed (fmt --check found a file not canonical, size found a
     tree over budget, ...)
  2  bad input: a malformed tree file, a wrong argument, an unreadable file
  130 interrupted (Ctrl-C)
  143 terminated (SIGTERM); temporary files are removed and workers stopped
A closed or unwritable stdin/stdout is bad input too (one line, exit 2): see kbt.cli.streams.
"""

from __future__ import annotations

import os
import sys

# kbt's numpy work is elementwise, one simulation per core: OpenBLAS's thread pool would only cost
# start-up time and spin on shared cores.  Set before numpy is first imported; the user's setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# name -> "module:attribute"; one line a command.
COMMANDS = {
    "fmt": "kbt.cli.fmt:fmt",
    "show": "kbt.cli.show:show",
    "sim": "kbt.cli.sim:sim",
    "evolve": "kbt.cli.evolve:evolve",
    "plot": "kbt.cli.plot:plot",
    "report": "kbt.cli.report:report",
    "simplify": "kbt.cli.simplify:simplify",
    "size": "kbt.cli.size:size",
    "compile": "kbt.cli.compile:compile_",
    "firmware": "kbt.cli.firmware:firmware",
    "convert": "kbt.cli.convert:convert",
    "trace": "kbt.cli.trace:trace",
}


# name -> the first paragraph of its help: what `kbt --help` lists, without importing every command
# (`kbt sim` alone loads the simulator).  tests/test_startup.py checks them against the commands.
SUMMARIES = {
    "fmt": "Print a tree in canonical form (exit 1 with --check if not canonical).",
    "show": "Draw a tree in the terminal, or as Graphviz with --dot.",
    "sim": "Simulate a tree over many runs and print its fitness.",
    "evolve": "Evolve behaviour trees for the foraging task (the paper's strongly typed GP).",
    "plot": "Draw Fig 3: max fitness per generation across lineages, and the final re-evaluation.",
    "report": "Table 4 of the paper for evolution runs: one row per lineage, best first.",
    "simplify": "Prune a tree without changing what the robot does; print it in canonical form.",
    "size": "Report each tree's bytes, depth, stack and r_usage; exit 1 if any is over --max-usage.",
    "compile": "Emit a tree as a C header (uint8_t image for the kbt runtime); --runtime DIR writes the runtime.",
    "firmware": "Write a kilobot program for a tree: the paper's controller in C around it, and a Makefile.",
    "convert": "Convert a tree (.bt, BT.CPP .xml or kbt .json) to another form.",
    "trace": "Show which nodes a tree ticked each tick, what each returned, the blackboard and motors.",
}


def run() -> None:
    """The `kbt` program: `kbt sim` of arguments kbt.cli.simrun reads itself runs without loading click (a
    tenth of a short simulation's start-up); everything else (help, errors, other commands and options) is
    click's `main`."""
    from .simrun import fast_arguments

    arguments = fast_arguments(sys.argv[1:])
    if arguments is None:
        from .group import main

        main()
        return
    _defer_imports()
    from .simrun import run_fast

    run_fast(arguments)


class _Deferred(type(sys)):
    """A module whose body runs when one of its attributes is first asked for (see _defer_imports)."""

    def __getattr__(self, name: str):  # (only for what the module does not hold yet: all but its spec)
        real = vars(self).get("_real_module")
        if real is None:
            import importlib

            if sys.modules.get(self.__name__) is self:
                del sys.modules[self.__name__]
            real = importlib.import_module(self.__name__)
            vars(self).update(vars(real))  # those that hold this object see the real module's names
            self._real_module = real
        return getattr(real, name)


# Imported by dataclasses but used by none of a plain `kbt sim`'s classes and calls: inspect (with ast, dis
# and tokenize: a quarter of its own start-up) only to describe a class without a docstring, and kbt's
# dataclasses all have one; copy (with weakref: 1 ms) only for deepcopy in asdict and astuple.
DEFERRED = ("inspect", "copy")


def _defer_imports() -> None:
    """Import each of DEFERRED when it is first used rather than when it is first imported.

    (importlib's LazyLoader would not do: the import statement itself reads the module's attributes.)"""
    from kbt.cache import find_spec  # (importlib.util's, without importlib.util)

    for name in DEFERRED:
        if name in sys.modules:
            continue
        spec = find_spec(name)
        if spec is None:
            continue
        module = _Deferred(name)
        module.__spec__, module.__loader__, module.__file__ = spec, spec.loader, spec.origin
        module.__package__ = ""
        sys.modules[name] = module


def __getattr__(name: str):
    # `main` (the click group) and its class load click: only when asked for.
    if name in ("main", "_Group"):
        from . import group

        return getattr(group, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Commands that do not simulate import none of the simulator's heavy dependencies (start-up time)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("numba", "pymunk", "dask", "distributed", "scipy")
PROBE = """
import sys
from kbt.cli import main
sys.argv = ["kbt", *sys.argv[1:]]
try:
    main()
except SystemExit:
    pass
print("HEAVY", sorted(m for m in {heavy!r} if m in sys.modules))
"""


@pytest.mark.parametrize("args", [
    ["fmt", "trees/paper_fig5.bt"],
    ["size", "trees/paper_fig5.bt"],
    ["simplify", "trees/paper_fig5.bt"],
    ["compile", "trees/paper_fig5.bt"],
    ["show", "trees/paper_fig5.bt"],
], ids=lambda a: a[0])
def test_non_simulating_commands_import_no_heavy_dependency(args, tmp_path):
    if args[0] == "compile":
        args = [*args, "-o", str(tmp_path / "bt_tree.h")]
    r = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY), *args], capture_output=True, text=True,
                       timeout=120, check=False)
    last = r.stdout.strip().splitlines()[-1]
    assert last == "HEAVY []", (last, r.stderr[-500:])

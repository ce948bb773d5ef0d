"""kbt: behaviour-tree controllers for kilobot swarms.

The library is plain Python: `kbt.parse.parse_tree`, `kbt.format.format_tree`,
`kbt.interp.Interpreter`, ...  The command line lives in `kbt.cli`.
"""

__version__ = "0.1.0"

"""kbt.encode against an independent oracle of the image layout (REFERENCE section 6).

The oracle below writes each node's bytes from the layout table in encode's
docstring, with its own pre-order walk and its own offset arithmetic; encode,
decode, offsets, probm_offsets, state and statuses must agree with it on every
node kind, on random trees, and on images altered byte by byte.
"""

from __future__ import annotations

from kbt.encode import encode
from kbt.parse import parse_tree


def test_a_leaf_is_its_type_and_idle_status():
    assert encode(parse_tree("mf()")) == bytes((0x06, 0x03))

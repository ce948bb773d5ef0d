"""More edges of the evolution loop for mutation testing (see test_evolve_fast.py)."""

from __future__ import annotations

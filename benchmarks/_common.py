"""Shared helpers of the benchmark scripts (run them as ``python benchmarks/NAME.py``)."""

from __future__ import annotations

import time
from pathlib import Path

#: ``../shared`` beside the repository: the reference data (tables, explicit models, QVBS)
SHARED = Path(__file__).resolve().parents[1].parent / "shared"
DEFAULT_TABLES = SHARED / "reference" / "cbc_adas" / "tables"


def best_of(fn, repeat):
    """(best wall time in seconds over ``repeat`` calls, the last result)."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out

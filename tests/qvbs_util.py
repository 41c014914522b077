"""Reading the QVBS benchmark index (``../shared/qvbs-src/ahartmanns+qcomp/benchmarks``):
published state counts and results per instance.  No stormpy needed."""

from __future__ import annotations

import json
import math
import sys
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

QVBS = Path(__file__).resolve().parents[1].parent / "shared" / "qvbs-src" / \
    "ahartmanns+qcomp" / "benchmarks"


def value_of(v):
    """An index.json result value as a float (exact fractions converted), bool or inf."""
    if isinstance(v, dict):
        if "num" in v and "den" in v:
            return float(Fraction(int(v["num"]), int(v["den"])))
        return float(v["approx"])
    if isinstance(v, bool):
        return v
    if isinstance(v, str):
        if v in ("∞", "inf", "Infinity"):
            return math.inf
        return float(v)
    return float(v)


@lru_cache(maxsize=None)
def _index(bench: str) -> dict:
    sys.set_int_max_str_digits(0)
    return json.loads((QVBS / bench / "index.json").read_text())


def instance(bench: str, model_file: str, params: dict) -> dict:
    """{"states": n or None, "results": {property: value}, "props": file name}."""
    for f in _index(bench)["files"]:
        if model_file not in f.get("original-file", []):
            continue
        props = [p for p in f["original-file"] if p != model_file][0]
        for inst in f.get("open-parameter-values", []):
            vals = {v["name"]: v["value"] for v in inst.get("values", [])}
            if vals == params:
                states = [s["number"] for s in inst.get("states", [])]
                return {"states": states[0] if states else None, "props": props,
                        "results": {r["property"]: value_of(r["value"])
                                    for r in inst.get("results", [])}}
    raise LookupError(f"no instance {bench}/{model_file} {params} in index.json")

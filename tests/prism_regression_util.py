"""PRISM's regression tests (``prism-tests/functionality/verify/{dtmcs,mdps}``) read for the
native front end: every ``// RESULT (consts): value`` with its property and the constants
it is for (from the RESULT line and the ``.args`` file's ``-const``)."""

from __future__ import annotations

import re
from pathlib import Path

from storm_util import PRISM_TESTS

VERIFY = PRISM_TESTS / "functionality" / "verify"
MODEL_EXTS = (".prism", ".nm", ".pm")


def model_of(props: Path) -> Path | None:
    """``x.nm.props``, ``x.nm.fair.props`` -> ``x.nm`` (if it exists)."""
    name = props.name
    for ext in MODEL_EXTS:
        i = name.find(ext + ".")
        if i > 0:
            cand = props.with_name(name[:i + len(ext)])
            if cand.exists():
                return cand
    return None


def _consts(text: str) -> dict[str, str]:
    out = {}
    for item in text.split(","):
        if "=" in item:
            k, v = item.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def args_constants(props: Path) -> list[dict[str, str]]:
    """The ``-const`` settings of the ``.args`` file (one dict per line that has one)."""
    args = props.with_name(props.name + ".args")
    out = []
    if args.exists():
        for line in args.read_text().splitlines():
            m = re.search(r"-const\s+(\S+)", line)
            if m:
                out.append(_consts(m.group(1)))
    return out


def result_cases(props: Path):
    """[(line, property text, constants dict, result text)]."""
    out = []
    pending: list[tuple[dict, str]] = []
    for i, raw in enumerate(props.read_text().splitlines(), start=1):
        line = raw.strip()
        m = re.match(r"//\s*RESULT\s*(?:\(([^)]*)\))?\s*:\s*(.*)$", line)
        if m:
            pending.append((_consts(m.group(1) or ""), m.group(2).strip()))
            continue
        if not line or line.startswith("//"):
            continue
        if pending and not line.startswith(("const ", "label ", "formula ")):
            text = line.split("//")[0].rstrip().rstrip(";").strip()
            for consts, result in pending:
                out.append((i, text, consts, result))
            pending = []
    return out


def prop_files():
    if not VERIFY.is_dir():
        return []
    out = []
    for sub in ("dtmcs", "mdps"):
        for props in sorted((VERIFY / sub).rglob("*.props")):
            if model_of(props) is not None:
                out.append(props)
    return out

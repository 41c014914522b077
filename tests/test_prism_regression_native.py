"""PRISM's own regression tests run through mcadas alone (no stormpy): each model under
``prism-tests/functionality/verify/{dtmcs,mdps}`` is built by mcadas's PRISM front end for the
constants of each ``// RESULT`` line, and the property is checked with mcadas's defaults.
Every result must match PRISM's (relative 1e-6, as PRISM's test mode), or the property is
reported unsupported with its reason; the numbers of both are pinned here, so a regression
(or a newly supported feature) shows up as a change."""

from __future__ import annotations

import collections
import math
import warnings

import pytest

import mcadas
from mcadas.errors import PropertyError, UnsupportedError
from mcadas.pctl.parser import parse_constants, parse_properties
from mcadas.prism import load_prism, parse_prism

from prism_regression_util import VERIFY, args_constants, model_of, prop_files, result_cases
from test_golden import parse_result, result_matches

MAX_STATES = 200_000

#: pinned outcome of the whole run (update when mcadas learns a feature)
EXPECTED_MATCHED = 373
EXPECTED_UNSUPPORTED = 321


def _short(e: Exception) -> str:
    return str(e).split(": ", 1)[-1][:160]


def run_all():
    """(matched, Counter of unsupported reasons, [mismatch descriptions])."""
    matched = 0
    unsupported: collections.Counter = collections.Counter()
    mismatches = []
    models = {}
    for props in prop_files():
        model_path = model_of(props)
        text = props.read_text()
        base = (args_constants(props) or [{}])[0]
        prog = parse_prism(model_path.read_text(), source=str(model_path))
        model_consts = {c.name for c in prog.constants}
        for line, prop_text, consts, result in result_cases(props):
            where = f"{props.relative_to(VERIFY)}:{line}"
            want = parse_result(result)
            if want is None:
                kind = "a Pareto set" if result.startswith("[") else (result.split() or [""])[0]
                unsupported[f"RESULT is not a single value ({kind})"] += 1
                continue
            cs = {**base, **consts}
            try:
                values = parse_constants(",".join(f"{k}={v}" for k, v in cs.items())) if cs else {}
            except PropertyError:
                unsupported["constant ranges in RESULT/-const"] += 1
                continue
            mkey = (model_path, tuple(sorted((k, v) for k, v in values.items()
                                             if k in model_consts)))
            if mkey not in models:
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        models[mkey] = load_prism(model_path, dict(mkey[1]))
                except UnsupportedError as e:
                    models[mkey] = e
            model = models[mkey]
            if isinstance(model, Exception):
                unsupported[f"model: {_short(model)}"] += 1
                continue
            try:
                pf = parse_properties(text, constants=values or None, source=str(props))
                node = next((p.node for p in pf if p.line == line), None)
                if node is None:
                    raise PropertyError(f"no property at line {line}")
                res = mcadas.check(model, node, constants=pf.constant_values(values or None)
                                   or None)
            except (UnsupportedError, PropertyError) as e:
                unsupported[_reason(e)] += 1
                continue
            got = res.value
            if result_matches(got, want):
                matched += 1
            else:
                mismatches.append(f"{where}: {prop_text} {cs or ''}: got {got}, PRISM {result}")
    return matched, unsupported, mismatches


def _reason(e: Exception) -> str:
    msg = str(e)
    low = msg.lower()
    for key, reason in (("ltl", "LTL path formulas"), ("multi(", "multi-objective queries"),
                        ("filter", "filter(...)"), ("ctl path quantifier", "CTL A/E"),
                        ("reward-bounded", "reward-bounded path formulas"),
                        ("step-bounded f inside r", "step-bounded F inside R[...]"),
                        ("r[...] needs a reward path formula", "co-safe LTL rewards R[phi]"),
                        ("r[...] supports f phi", "co-safe LTL rewards R[phi]")):
        if key in low:
            return f"unsupported: {reason}"
    return f"{type(e).__name__}: {msg[:100]}"


@pytest.fixture(scope="module")
def outcome():
    if not VERIFY.is_dir():
        pytest.skip(f"PRISM regression tests not found at {VERIFY}")
    return run_all()


def test_no_result_differs(outcome):
    matched, unsupported, mismatches = outcome
    assert not mismatches, "\n".join(mismatches)


def test_counts_are_pinned(outcome, capsys):
    matched, unsupported, mismatches = outcome
    with capsys.disabled():
        print(f"\nPRISM regression (native): {matched} matched, "
              f"{sum(unsupported.values())} unsupported: {dict(unsupported)}")
    assert (matched, sum(unsupported.values())) == (EXPECTED_MATCHED, EXPECTED_UNSUPPORTED)

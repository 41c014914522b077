"""PRISM's own regression tests run through mcadas alone (no stormpy): each model under
``prism-tests/functionality/verify/{dtmcs,mdps}`` is built by mcadas's PRISM front end for the
constants of each ``// RESULT`` line, and the property is checked with mcadas's defaults.

Every result must match PRISM's (relative 1e-6, as PRISM's test mode) and, for a finite
number, lie within the result's guaranteed bounds (``value_lower``/``value_upper``, widened by
the same tolerance), or the property is refused for one of the reasons in
``EXPECTED_UNSUPPORTED``.  A property file that mcadas cannot parse as a whole (one LTL
property in it) is read property by property, so its PCTL properties are still checked.
The number of matches and the refusals per reason are pinned: a regression, a new kind of
refusal or a newly supported feature shows up as a change.

(An earlier variant built the models with stormpy and exported DRN; it is retired: Storm
cannot build a third of the current files (interval updates, files without a model type,
constants given by ``.args``/RESULT lines), and what it could build is covered here.)"""

from __future__ import annotations

import collections
import math
import warnings

import pytest

import mcadas
from mcadas.errors import PropertyError, PropertySyntaxError, UnsupportedError, UserError
from mcadas.pctl.parser import parse_constants, parse_properties
from mcadas.prism import load_prism, parse_prism

from prism_regression_util import VERIFY, args_constants, model_of, prop_files, result_cases
from test_golden import parse_result, result_matches

#: pinned outcome of the whole run (update when mcadas learns a feature): results that
#: match PRISM's, and the other RESULT lines by reason
EXPECTED_MATCHED = 412
EXPECTED_UNSUPPORTED: dict[str, int] = {
    "unsupported: LTL path formulas (mcadas checks PCTL)": 181,
    "unsupported: CTL path quantifiers A[...] / E[...]": 33,
    "unsupported: co-safe LTL rewards R[phi U psi]": 10,
    "unsupported: co-safe LTL rewards R[state formula]": 15,
    "unsupported: a state formula as an LTL path formula (P[true])": 3,
    "unsupported: multi(...) with a P[G ...] objective": 3,
    "RESULT is not a single value (NaN)": 3,
    "RESULT is not a single value (a Pareto set)": 20,
    # PRISM's RESULT is Error (empty step windows F<0, G[1,0]; negative bounds; A/E with
    # step bounds; co-safe rewards of formulas that are not co-safe): mcadas refuses too
    "refused as PRISM does (RESULT: Error): PropertyError": 6,
    "refused as PRISM does (RESULT: Error): UnsupportedError": 8,
}

RTOL, ATOL = 1e-6, 1e-9     # as result_matches
_ERROR = object()           # RESULT: Error (PRISM refuses the property)


# What each refusal means (first matching (exception type, message fragment) wins).  The
# messages are mcadas's own; a refusal that matches none is reported with its message, so it
# shows up in the pinned tally as a new reason.
_REASONS = (
    (UnsupportedError, "ltl-style path formula", "LTL path formulas (mcadas checks PCTL)"),
    (UnsupportedError, "r[...] supports f phi", "co-safe LTL rewards R[phi U psi]"),
    (PropertySyntaxError, "r[...] needs a reward path formula",
     "co-safe LTL rewards R[state formula]"),
    (PropertySyntaxError, "p[...] needs a path formula",
     "a state formula as an LTL path formula (P[true])"),
    (UnsupportedError, "ctl path quantifier", "CTL path quantifiers A[...] / E[...]"),
    (UnsupportedError, "multi(...) supports p objectives with f, u",
     "multi(...) with a P[G ...] objective"),
    (UnsupportedError, "reward-bounded", "reward-bounded path formulas"),
)


def _reason(e: Exception) -> str:
    low = str(e).lower()
    for cls, key, reason in _REASONS:
        if isinstance(e, cls) and key in low:
            return f"unsupported: {reason}"
    return f"{type(e).__name__}: {str(e)[:160]}"


def _definitions(text: str) -> str:
    """The file's one-line const/label/formula definitions (for reading one property)."""
    keep = []
    for raw in text.splitlines():
        line = raw.split("//")[0].strip()
        if line.startswith(("const ", "label ", "formula ")):
            keep.append(line if line.endswith(";") else line + ";")
    return "\n".join(keep)


def _property(text: str, line: int, prop_text: str, values: dict, source: str):
    """(node, constant values) of the property at ``line``: from the whole file, or (if the
    file does not parse as a whole) from its definitions and that property alone."""
    try:
        pf = parse_properties(text, constants=values or None, source=source)
    except (UnsupportedError, PropertyError):
        pf = parse_properties(_definitions(text) + "\n" + prop_text + "\n",
                              constants=values or None, source=f"{source}:{line}")
        if len(pf) != 1:
            raise AssertionError(f"{source}:{line}: read {len(pf)} properties from "
                                 f"{prop_text!r}")
        return pf[0].node, pf.constant_values(values or None)
    node = next((p.node for p in pf if p.line == line), None)
    if node is None:
        raise AssertionError(f"{source}: no property at line {line}")
    return node, pf.constant_values(values or None)


def _within_bounds(res, want) -> str | None:
    """None if a finite numeric ``want`` lies within the result's guaranteed bounds."""
    if isinstance(want, bool) or not math.isfinite(want) or res.is_boolean:
        return None
    lo, up = res.value_lower, res.value_upper
    if lo is None or up is None:
        return f"no bounds for the value {res.value}"
    tol = ATOL + RTOL * abs(want)
    if not lo - tol <= want <= up + tol:
        return f"bounds [{lo}, {up}] miss PRISM's {want}"
    return None


def run_all():
    """(matched, Counter of unsupported reasons, [mismatch descriptions]); properties PRISM
    refuses (``RESULT: Error``) and mcadas refuses too count under "refused as PRISM does"."""
    matched = 0
    refused_as_prism: collections.Counter = collections.Counter()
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
            if result.lower().startswith("error"):
                want = _ERROR
            elif want is None:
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
            if want is _ERROR:          # PRISM refuses: so must mcadas, with a user error
                try:
                    node, cvals = _property(text, line, prop_text, values, str(props))
                    res = mcadas.check(model, node, constants=cvals or None)
                except UserError as e:
                    refused_as_prism[type(e).__name__] += 1
                else:
                    mismatches.append(f"{where}: {prop_text} {cs or ''}: got {res.value}, "
                                      f"PRISM {result}")
                continue
            if isinstance(model, Exception):
                unsupported[f"model: {str(model).split(': ', 1)[-1][:160]}"] += 1
                continue
            try:
                node, cvals = _property(text, line, prop_text, values, str(props))
                res = mcadas.check(model, node, constants=cvals or None)
            except (UnsupportedError, PropertyError) as e:
                unsupported[_reason(e)] += 1
                continue
            got = res.value
            if not result_matches(got, want, rtol=RTOL, atol=ATOL):
                mismatches.append(f"{where}: {prop_text} {cs or ''}: got {got}, PRISM {result}")
            elif (miss := _within_bounds(res, want)) is not None:
                mismatches.append(f"{where}: {prop_text} {cs or ''}: {miss}")
            else:
                matched += 1
    for name, n in refused_as_prism.items():
        unsupported[f"refused as PRISM does (RESULT: Error): {name}"] += n
    return matched, unsupported, mismatches


@pytest.fixture(scope="module")
def outcome():
    if not VERIFY.is_dir():
        pytest.skip(f"PRISM regression tests not found at {VERIFY}")
    return run_all()


def test_no_result_differs(outcome):
    _, _, mismatches = outcome
    assert not mismatches, "\n".join(mismatches)


def test_counts_are_pinned(outcome, capsys):
    matched, unsupported, _ = outcome
    with capsys.disabled():
        print(f"\nPRISM regression (native): {matched} matched, "
              f"{sum(unsupported.values())} unsupported: {dict(unsupported)}")
    assert matched == EXPECTED_MATCHED
    assert dict(unsupported) == EXPECTED_UNSUPPORTED

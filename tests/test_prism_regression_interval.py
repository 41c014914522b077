"""PRISM's regression tests for interval models, run through mcadas alone:
``prism-tests/functionality/verify/{idtmcs,imdps}``.  Each model is built by mcadas's PRISM
front end (``[lo,hi] : (x'=1)`` updates) for the constants of each ``// RESULT`` line and of
its ``.args`` lines, and each property is checked with mcadas's defaults.  Every result must
match PRISM's (relative 1e-6 as in PRISM's test mode, or within mcadas's certified bounds), or
be reported unsupported with its reason; the numbers of both are pinned here."""

from __future__ import annotations

import collections
import re
import warnings

import pytest

import mcadas
from mcadas.engine import SolverEnv
from mcadas.errors import NotConvergedError, PrismError, PropertyError, UnsupportedError
from mcadas.pctl.parser import parse_constants, parse_properties
from mcadas.prism import load_prism, parse_prism

from prism_regression_util import VERIFY, model_of, result_cases
from test_golden import parse_result, result_matches

#: iteration budget per property (keeps the default run short; hitting it is reported)
ENV = SolverEnv(max_iterations=20_000)
#: pinned outcome (update when mcadas learns a feature)
EXPECTED_MATCHED = 169
EXPECTED_UNSUPPORTED = 51
#: results where PRISM's published number (value iteration from below, not certified)
#: lies outside mcadas's certified bounds; test_coin2_against_the_vertex_mdp confirms
#: mcadas's values independently
KNOWN_DIFFERENCES = {"imdps/coin2_int.prism.props:21", "imdps/coin2_int.prism.props:23"}


def _args_lines(props):
    """One constants dict per (uncommented) line of the .args file, every ``-const`` of it."""
    args = props.with_name(props.name + ".args")
    out = []
    if args.exists():
        for line in args.read_text().splitlines():
            if line.strip().startswith("#"):
                continue
            consts = {}
            for m in re.finditer(r"-const\s+(\S+)", line):
                for item in m.group(1).split(","):
                    if "=" in item:
                        k, v = item.split("=", 1)
                        consts[k.strip()] = v.strip()
            out.append(consts)
    return out or [{}]


def _prop_files():
    if not VERIFY.is_dir():
        return []
    return [p for sub in ("idtmcs", "imdps") for p in sorted((VERIFY / sub).glob("*.props"))
            if model_of(p) is not None]


def run_all():
    matched = 0
    unsupported: collections.Counter = collections.Counter()
    mismatches, checked = [], []
    models = {}
    for props in _prop_files():
        model_path = model_of(props)
        text = props.read_text()
        prog = parse_prism(model_path.read_text(), source=str(model_path))
        model_consts = {c.name for c in prog.constants}
        for line, prop_text, consts, result in result_cases(props):
            want = parse_result(result)
            if want is None:
                unsupported[f"RESULT is not a single value ({result.split()[0]})"] += 1
                continue
            # the .args line whose constants agree with the RESULT line's
            bases = [b for b in _args_lines(props)
                     if all(b.get(k, v) == v for k, v in consts.items())] or [{}]
            cs = {**bases[0], **consts}
            try:
                values = parse_constants(",".join(f"{k}={v}" for k, v in cs.items())) \
                    if cs else {}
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
                except (UnsupportedError, PrismError) as e:
                    models[mkey] = e
            model = models[mkey]
            where = f"{props.relative_to(VERIFY)}:{line} {cs or ''}"
            if isinstance(model, Exception):
                unsupported[f"model: {str(model)[:120]}"] += 1
                continue
            try:
                pf = parse_properties(text, constants=values or None, source=str(props))
                node = next((p.node for p in pf if p.line == line), None)
                if node is None:
                    raise PropertyError(f"no property at line {line}")
                res = mcadas.check(model, node,
                                   constants=pf.constant_values(values or None) or None,
                                   env=ENV)
            except (UnsupportedError, PropertyError) as e:
                unsupported[f"{type(e).__name__}: {str(e)[:100]}"] += 1
                continue
            except NotConvergedError:
                unsupported[f"not converged within {ENV.max_iterations} iterations (the "
                            f"test's budget)"] += 1
                continue
            got = res.value
            ok = result_matches(got, want)
            if not ok and isinstance(want, float) and not res.is_boolean:
                s = int(model.initial_states[0])
                tol = 1e-6 * max(abs(want), 1e-300)
                ok = res.lower[s] - tol <= want <= res.upper[s] + tol
            if ok:
                matched += 1
                checked.append(where)
            elif f"{props.relative_to(VERIFY)}:{line}" not in KNOWN_DIFFERENCES:
                mismatches.append(f"{where}: {prop_text}: got {got}, PRISM {result}")
    return matched, unsupported, mismatches


pytestmark = pytest.mark.slow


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
        print(f"\nPRISM interval regression (native): {matched} matched, "
              f"{sum(unsupported.values())} unsupported: {dict(unsupported)}")
    assert (matched, sum(unsupported.values())) == (EXPECTED_MATCHED, EXPECTED_UNSUPPORTED)


def test_coin2_against_the_vertex_mdp():
    """Pmaxmax on coin2_int equals Pmax on the MDP whose choices are (row, vertex of the
    row's interval polytope) pairs, solved by the nominal engine."""
    from test_robust import vertex_mdp

    path = VERIFY / "imdps" / "coin2_int.prism"
    if not path.exists():
        pytest.skip(f"{path} not found")
    m = load_prism(path, {"K": 2})
    prop = 'F "finished" & !"agree"'
    r = mcadas.check(m, f"Pmaxmax=? [{prop}]", precision=1e-9)
    vm = vertex_mdp(m).with_(labels=dict(m.labels), valuations=m.valuations)
    v = mcadas.check(vm, f"Pmax=? [{prop}]", precision=1e-9)
    assert abs(r.value - v.value) < 1e-8
    # PRISM's published 0.324995 is below both certified intervals
    assert r.value_lower > 0.324995 + 1e-6 and v.value_lower > 0.324995 + 1e-6

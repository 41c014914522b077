"""Golden results: model files in ``tests/golden/`` beside property files with ``// RESULT:``
lines, plus regression tests for engine bugs found by the differential tests.

Anyone can extend ``tests/golden/``: add a model (any format :func:`mcadas.load_model`
reads: ``.drn``, ``.tra`` with its ``.lab``/``.srew``..., ``.npz``) and a property file named
after it with ``.props`` appended (``t2.drn`` -> ``t2.drn.props``).  Each property is preceded
by ``// RESULT: value`` (a number, a fraction ``1/3``, ``Infinity``, ``true``/``false``);
``// METHODS: auto`` restricts the methods (default: every method that applies).  Every
property is checked under every method, against its result within 1e-6 (relative).
"""

from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import mcadas
from mcadas.errors import UnsupportedError
from mcadas.models import Dtmc, Mdp, RewardModel

GOLDEN = Path(__file__).resolve().parent / "golden"
DTMC_METHODS = ("auto", "linear", "interval", "topological", "elimination", "value")
MDP_METHODS = ("auto", "interval", "policy", "topological", "value")


def parse_result(text: str):
    """A PRISM ``// RESULT:`` value: bool, float (inf for Infinity) or None (unknown)."""
    t = text.strip().split()[0] if text.strip() else ""
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("infinity", "inf", "+infinity"):
        return math.inf
    if low in ("-infinity", "-inf"):
        return -math.inf
    if low in ("nan", "?"):
        return None
    try:
        return float(Fraction(t))
    except (ValueError, ZeroDivisionError):
        try:
            return float(t)
        except ValueError:
            return None


def read_result_props(path: Path):
    """[(line, property text, result text, methods)] from a file with ``// RESULT:`` lines.

    A property is the next non-comment, non-empty line after a RESULT line (a trailing
    ``;`` is dropped).  ``const``/``label`` lines are not properties.
    """
    out = []
    pending = None
    methods = None
    for i, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        m = re.match(r"//\s*RESULT\s*(?:\([^)]*\))?\s*:\s*(.*)$", line)
        if m:
            pending = m.group(1).strip()
            continue
        m = re.match(r"//\s*METHODS\s*:\s*(.*)$", line)
        if m:
            methods = tuple(x.strip() for x in m.group(1).split(","))
            continue
        if not line or line.startswith("//"):
            continue
        if pending is not None and not line.startswith(("const ", "label ", "formula ")):
            out.append((i, line.rstrip(";").strip(), pending, methods))
            pending = None
            methods = None
    return out


def result_matches(got, want, *, rtol=1e-6, atol=1e-9) -> bool:
    if isinstance(want, bool):
        return isinstance(got, (bool, np.bool_)) and bool(got) == want
    if isinstance(got, (bool, np.bool_)) or not isinstance(got, (int, float)):
        return False
    if math.isinf(want):
        return got == want
    return abs(got - want) <= atol + rtol * abs(want)


def _golden_cases():
    cases = []
    for props in sorted(GOLDEN.glob("*.props")):
        model = props.with_name(props.name[:-len(".props")])
        for line, prop, result, methods in read_result_props(props):
            cases.append(pytest.param(model, prop, result, methods,
                                      id=f"{model.name}:{line}"))
    return cases


_MODELS = {}


@pytest.mark.parametrize("model_path,prop,result,methods", _golden_cases())
def test_golden(model_path, prop, result, methods):
    if model_path not in _MODELS:
        _MODELS[model_path] = mcadas.load_model(model_path)
    model = _MODELS[model_path]
    want = parse_result(result)
    assert want is not None, f"cannot read RESULT {result!r}"
    run = methods or (MDP_METHODS if model.is_mdp else DTMC_METHODS)
    for method in run:
        try:
            res = mcadas.check(model, prop, method=method, scheduler=model.is_mdp)
        except UnsupportedError as e:
            if method != "auto" and "method" in str(e):
                continue            # e.g. acyclic on a cyclic model
            raise
        loose = method == "value"
        assert result_matches(res.value, want, rtol=1e-4 if loose else 1e-6), \
            f"{prop} [{method}]: got {res.value}, expected {result}"
        if not res.is_boolean and res.lower is not None and not loose and \
                res.accuracy != "estimated" and not prop.startswith("filter") and \
                isinstance(want, float) and math.isfinite(want):
            s = int(model.initial_states[0])
            tol = 1e-9 * (1 + abs(want))
            assert res.lower[s] - tol <= want <= res.upper[s] + tol, \
                f"{prop} [{method}]: [{res.lower[s]}, {res.upper[s]}] misses {want}"


def test_golden_folder_is_not_empty():
    assert _golden_cases(), f"no golden property files in {GOLDEN}"


def test_result_parsing():
    assert parse_result("1/3") == pytest.approx(1 / 3)
    assert parse_result("Infinity") == math.inf
    assert parse_result("true") is True
    assert parse_result("0.16650390625 // comment") == 0.16650390625
    assert parse_result("?") is None


# ----------------------------------------------------------------------------- regressions
def _ovi_mdp():
    """Seed 10027 of the differential tests: the optimistic upper guess x(1+d) has no slack
    at the zero-reward state s3, so the certificate always failed (13% of random MDPs)."""
    P = [[1, 0, 0, 0],                 # s0: goal, absorbing
         [1 / 5, 0, 4 / 5, 0],         # s1 (r = 2 on the action)
         [1 / 3, 1 / 3, 1 / 3, 0],     # s2 (r = 2 on the state)
         [1 / 5, 3 / 5, 0, 1 / 5],     # s3 choice 0 (no reward)
         [1 / 3, 1 / 3, 0, 1 / 3]]     # s3 choice 1 (no reward)
    import scipy.sparse as sp
    return Mdp(sp.csr_matrix(np.array(P)), group_starts=[0, 1, 2, 3, 5], initial_states=[3],
               labels={"goal": np.array([1, 0, 0, 0], bool)},
               rewards={"r": RewardModel(state=np.array([0, 0, 2.0, 0]),
                                         action=np.array([0, 2.0, 0, 0, 0]))})


@pytest.mark.parametrize("method", ["auto", "interval", "topological", "policy"])
def test_regression_ovi_certificate_zero_reward_states(method):
    m = _ovi_mdp()
    # x1 = 2 + 4/5 x2, x2 = 2 + (x1 + x2)/3 -> x1 = 22/3, x2 = 20/3; x3 = min(3/4, 1/2) x1
    want = np.array([0, 22 / 3, 20 / 3, 11 / 3])
    for prop in ('Rmin=? [F "goal"]', 'Rmin=? [C]'):
        r = mcadas.check(m, prop, method=method)
        assert np.allclose(r.values, want, rtol=1e-6, atol=0), (prop, r.values)
        assert (r.lower <= want + 1e-12).all() and (r.upper >= want - 1e-12).all()
    r = mcadas.check(m, 'Rmax=? [F "goal"]', method=method)
    assert r.values[3] == pytest.approx(5.5, rel=1e-6)


@pytest.mark.parametrize("seed", [24, 45, 70, 78, 99, 117, 118])
def test_regression_ovi_random_dtmcs(seed):
    """Random DTMCs on which the optimistic certificate failed under method='interval'."""
    from storm_util import random_model
    m = random_model(seed, "dtmc").model
    for prop in ('R=? [F "goal"]', 'R=? [C]'):
        exact = mcadas.check(m, prop, method="linear").values
        r = mcadas.check(m, prop, method="interval")
        fin = np.isfinite(exact)
        assert (np.isinf(r.values) == ~fin).all()
        assert np.allclose(r.values[fin], exact[fin], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("kind", ["dtmc", "mdp"])
def test_regression_lower_step_bound_keeps_bounds(kind):
    """P[F>=k] on a cyclic model: the bounds of the approximate unbounded part were replaced
    by the midpoint, so [lower, upper] claimed more than was known (and missed the truth)."""
    import scipy.sparse as sp
    # s0: {s0: 1/2, s1: 1/2} (MDP: or b: {x: 1}); s1: {s0: 1/2, g: 1/3, x: 1/6}; g, x absorb.
    # P(F g)(s0) = 2/3, and g needs at least 2 steps from s0, so P(F>=2 g)(s0) = 2/3.
    rows = [[0.5, 0.5, 0, 0], [0, 0, 0, 1], [0.5, 0, 1 / 3, 1 / 6], [0, 0, 1, 0], [0, 0, 0, 1]]
    labels = {"g": np.array([0, 0, 1, 0], bool)}
    if kind == "mdp":
        m = Mdp(sp.csr_matrix(np.array(rows)), group_starts=[0, 2, 3, 4, 5],
                initial_states=[0], labels=labels)
        prop = 'Pmax=? [F>=2 "g"]'
    else:
        m = Dtmc(sp.csr_matrix(np.array(rows[:1] + rows[2:])), initial_states=[0],
                 labels=labels)
        prop = 'P=? [F>=2 "g"]'
    r = mcadas.check(m, prop, method="interval")
    assert r.values[0] == pytest.approx(2 / 3, rel=1e-6)
    assert r.lower[0] <= 2 / 3 <= r.upper[0]
    assert (r.lower <= r.values).all() and (r.values <= r.upper).all()


@pytest.mark.parametrize("method", ["interval", "value", "auto"])
def test_regression_long_run_reward_above_one(method):
    """R=? [S] solved the transient part as a probability (a-priori upper bound 1), so
    interval iteration raised 'lower bound crossed upper bound' for rewards above 1."""
    import scipy.sparse as sp
    # s0 -> {s0: 1/2, s1: 1/4, s2: 1/4}; s1, s2 absorbing with rewards 5 and 2
    P = sp.csr_matrix(np.array([[0.5, 0.25, 0.25], [0, 1, 0], [0, 0, 1]]))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.array([7.0, 5, 2]))})
    r = mcadas.check(m, "R=? [S]", method=method)
    assert r.values == pytest.approx([3.5, 5, 2], rel=1e-5 if method == "value" else 1e-6)
    if r.accuracy != "estimated":
        assert (r.lower <= [3.5 + 1e-12, 5, 2]).all() and (r.upper >= [3.5 - 1e-12, 5, 2]).all()
    r = mcadas.check(m, "R=? [S]", method=method, relative=False, precision=1e-6)
    assert r.values[0] == pytest.approx(3.5, abs=1e-5 if method == "value" else 1e-6)

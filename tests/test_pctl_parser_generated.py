"""Generated round trips of the property printer and parser (hypothesis).

Separate from test_pctl_parser.py so that without hypothesis only these tests skip."""

import pytest

from mcadas.pctl import ast as A
from mcadas.pctl import parse_property

pytest.importorskip("hypothesis", reason="hypothesis is a test dependency (pip install "
                    "-e .[test])")
from hypothesis import given, settings, strategies as st  # noqa: E402


def _probability_bound_ok(bound):
    """Literal probability bounds outside [0, 1] are rejected by the parser (tested in
    test_pctl_handlers.py), so the generator leaves them out."""
    v = bound.value
    if isinstance(v, A.Neg) and isinstance(v.operand, (A.IntLiteral, A.RealLiteral)):
        return float(v.operand.value) == 0
    if isinstance(v, (A.IntLiteral, A.RealLiteral)):
        return 0 <= float(v.value) <= 1
    return True



_NAMES = st.sampled_from(["a", "b", "x", "t", "k", "length", "crashed", "T", "log", "E", "_v1"])
_leaf = st.one_of(
    st.builds(A.Ident, _NAMES),
    st.builds(A.Label, st.sampled_from(["init", "goal", "a b", "x-1"])),
    st.builds(A.IntLiteral, st.integers(0, 10 ** 6)),
    st.builds(A.RealLiteral, st.floats(0, 1e20, allow_nan=False, allow_infinity=False)),
    st.builds(A.BoolLiteral, st.booleans()),
)
_OPS = list(A.BOOL_OPS + A.COMPARISON_OPS + A.ARITH_OPS)


def _extend(inner):
    return st.one_of(
        st.builds(A.BinOp, st.sampled_from(_OPS), inner, inner),
        st.builds(A.Not, inner), st.builds(A.Neg, inner),
        st.builds(A.Ite, inner, inner, inner),
        st.builds(lambda n, xs: A.Func(n, tuple(xs)), st.sampled_from(["min", "max"]),
                  st.lists(inner, min_size=2, max_size=3)),
        st.builds(lambda ar: A.Func("floor", (ar,)), inner),
        st.builds(A.ProbOp, _paths(inner), st.sampled_from([None, "min", "max"]),
                  st.one_of(st.none(), st.builds(A.Bound, st.sampled_from(["<", "<=", ">", ">="]),
                                                 inner).filter(_probability_bound_ok))),
        st.builds(A.RewardOp, _reward_paths(inner),
                  st.one_of(st.none(), st.sampled_from(["time", "cost"]), st.integers(1, 3)),
                  st.sampled_from([None, "min", "max"])),
        st.builds(A.SteadyOp, inner),
        st.builds(A.Filter, st.sampled_from(A.FILTER_OPS), inner,
                  st.one_of(st.none(), inner)),
    )


def _step_bounds(inner):
    return st.one_of(
        st.none(),
        st.builds(lambda v, s: A.StepBound(upper=v, upper_strict=s), inner, st.booleans()),
        st.builds(lambda v, s: A.StepBound(lower=v, lower_strict=s), inner, st.booleans()),
        st.builds(lambda u, v: A.StepBound(u, v), inner, inner),
    )


def _paths(inner):
    simple = st.one_of(
        st.builds(A.Next, inner),
        st.builds(A.Eventually, inner, _step_bounds(inner)),
        st.builds(A.Globally, inner, _step_bounds(inner)),
        st.builds(A.Until, inner, inner, _step_bounds(inner)),
        st.builds(A.WeakUntil, inner, inner, _step_bounds(inner)),
        st.builds(A.Release, inner, inner, _step_bounds(inner)),
    )
    return st.one_of(simple, st.builds(A.Conditional, simple, simple))


def _reward_paths(inner):
    return st.one_of(st.builds(A.Eventually, inner), st.builds(A.Cumulative, st.none() | inner),
                     st.builds(A.Instantaneous, inner), st.just(A.LongRun()))


_exprs = st.recursive(_leaf, _extend, max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(_exprs)
def test_round_trip_generated(node):
    text = str(node)
    parsed = parse_property(text)
    assert parsed == node, text
    assert str(parsed) == text

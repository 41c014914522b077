"""Tests of state-expression evaluation (mcadas.pctl.expr)."""

from __future__ import annotations

import numpy as np
import pytest

from mcadas.errors import PropertyError, UnknownNameError, UnsupportedError
from mcadas.models import Dtmc, Valuations
from mcadas.pctl import ast as A
from mcadas.pctl import evaluate, evaluate_constant, parse_expression, parse_property


@pytest.fixture
def model():
    """Four states; x integer, crashed boolean, label "goal" and a label "crash"."""
    P = np.array([[0.5, 0.5, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 1.0]])
    vals = Valuations(("x", "t", "crashed"), {
        "x": np.array([0, 250, 500, 500]), "t": np.array([0, 10, 20, 25]),
        "crashed": np.array([False, False, False, True])})
    return Dtmc(P, initial_states=[0], valuations=vals,
                labels={"goal": np.array([0, 0, 1, 1], bool),
                        "crash": np.array([0, 0, 0, 1], bool),
                        "x": np.array([1, 1, 1, 1], bool)})


def ev(text, model, constants=None, **kw):
    return evaluate(parse_expression(text), model, constants, **kw)


def test_variables_and_comparisons(model):
    np.testing.assert_array_equal(ev("x = 500", model), [False, False, True, True])
    np.testing.assert_array_equal(ev("x=500 & t<21", model), [False, False, True, False])
    np.testing.assert_array_equal(ev("x != 0 | crashed", model), [False, True, True, True])
    np.testing.assert_array_equal(ev("!crashed => x > 100", model), [False, True, True, True])
    np.testing.assert_array_equal(ev("crashed <=> x = 500", model), [True, True, False, True])
    out = ev("crashed", model)
    assert out.dtype == np.bool_ and out.shape == (4,)


def test_arithmetic_types(model):
    out = ev("x + 2 * t - 1", model)
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, [-1, 269, 539, 549])
    out = ev("x / 2", model)  # division is real, as in PRISM
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, [0, 125, 250, 250])
    np.testing.assert_array_equal(ev("-x", model), [0, -250, -500, -500])
    np.testing.assert_array_equal(ev("min(x, 300, t * 20)", model), [0, 200, 300, 300])
    np.testing.assert_array_equal(ev("max(x, t)", model), [0, 250, 500, 500])
    np.testing.assert_array_equal(ev("floor(x / 3)", model), [0, 83, 166, 166])
    np.testing.assert_array_equal(ev("ceil(x / 3)", model), [0, 84, 167, 167])
    np.testing.assert_array_equal(ev("round(t / 4)", model), [0, 3, 5, 6])
    np.testing.assert_array_equal(ev("mod(t, 7)", model), [0, 3, 6, 4])
    np.testing.assert_array_equal(ev("pow(2, t / 5) = 16", model), [False, False, True, False])
    np.testing.assert_allclose(ev("log(x + 1, 10)", model)[:1], [0.0])
    np.testing.assert_array_equal(ev("crashed ? 1 : 0", model), [0, 0, 0, 1])
    np.testing.assert_array_equal(ev("x > 300 ? crashed : true", model),
                                  [True, True, False, True])


def test_literals_broadcast(model):
    np.testing.assert_array_equal(ev("true", model), [True] * 4)
    np.testing.assert_array_equal(ev("3", model), [3] * 4)
    assert ev("0.5", model).dtype == np.float64


def test_name_resolution_variable_then_label_then_constant(model):
    # "x" is both a variable and a label: the variable wins
    assert ev("x", model).dtype == np.int64
    # "crash" is only a label: usable bare or quoted
    np.testing.assert_array_equal(ev("crash", model), ev('"crash"', model))
    # "length" is a constant
    np.testing.assert_array_equal(ev("x = length", model, {"length": 500}),
                                  [False, False, True, True])
    # quoted "x" is the label, not the variable
    np.testing.assert_array_equal(ev('"x"', model), [True] * 4)
    # "init" always exists
    np.testing.assert_array_equal(ev('"init"', model), [True, False, False, False])
    np.testing.assert_array_equal(ev("init", model), [True, False, False, False])


def test_unknown_names_suggest(model):
    with pytest.raises(UnknownNameError) as info:
        ev("crahsed", model)
    e = info.value
    assert e.name == "crahsed"
    assert "did you mean 'crashed'?" in str(e)
    assert "x" in e.known and "goal" in e.known
    assert "--const crahsed=" in str(e)
    assert "\n" not in str(e)
    with pytest.raises(UnknownNameError, match='did you mean "goal"'):
        ev('"gaol"', model)
    with pytest.raises(UnknownNameError, match="is a variable: write it without quotes"):
        ev('"crashed"', model)
    with pytest.raises(LookupError):  # UnknownNameError is also a LookupError
        ev("nope", model)


def test_missing_deadlock_label_is_explained(model):
    with pytest.raises(UnknownNameError, match='label "deadlock" is not defined on this model'):
        ev('"deadlock"', model)


def test_type_errors(model):
    with pytest.raises(PropertyError, match="type error: & needs a boolean, but 'x' is an int"):
        ev("x & true", model)
    with pytest.raises(PropertyError, match="compares a boolean with a number"):
        ev("crashed = 1", model)
    with pytest.raises(PropertyError, match="needs a number"):
        ev("crashed + 1", model)
    with pytest.raises(PropertyError, match="needs a number"):
        ev("crashed < 1", model)
    with pytest.raises(PropertyError, match="mix a boolean and a number"):
        ev("crashed ? 1 : true", model)
    with pytest.raises(PropertyError, match="condition"):
        ev("x ? 1 : 2", model)
    with pytest.raises(PropertyError, match="mod"):
        ev("mod(x / 2, 3)", model)


def test_operators_need_the_checker(model):
    node = parse_property('P>0.5 [F "goal"] & !"crash"')
    with pytest.raises(UnsupportedError, match="needs the model checker"):
        evaluate(node, model)
    calls = []

    def nested(sub):
        calls.append(sub)
        return np.array([True, True, False, True])

    out = evaluate(node, model, nested=nested)
    np.testing.assert_array_equal(out, [True, True, False, False])
    assert calls == [node.left]
    # numeric queries combine arithmetically
    q = parse_property("1 - Pmin=? [F crash]")
    out = evaluate(q, model, nested=lambda s: np.array([0.25, 0.5, 0.0, 1.0]))
    np.testing.assert_allclose(out, [0.75, 0.5, 1.0, 0.0])


def test_path_formula_is_not_a_state_expression(model):
    with pytest.raises(PropertyError, match="path formula"):
        evaluate(A.Eventually(A.Label("goal")), model)


def test_model_without_valuations():
    m = Dtmc(np.eye(2), initial_states=[0], labels={"goal": np.array([False, True])})
    np.testing.assert_array_equal(evaluate(parse_expression("goal | init"), m), [True, True])
    with pytest.raises(UnknownNameError, match="variables: none"):
        evaluate(parse_expression("x = 1"), m)


def test_evaluate_constant():
    assert evaluate_constant(parse_expression("T - 1"), {"T": 21}) == 20
    assert evaluate_constant(parse_expression("2 * p"), {"p": 0.25}) == 0.5
    assert evaluate_constant(parse_expression("3 / 2")) == 1.5
    assert evaluate_constant(parse_expression("!b"), {"b": False}) is True
    v = evaluate_constant(parse_expression("min(4, 2)"))
    assert v == 2 and isinstance(v, int)
    with pytest.raises(UnknownNameError, match=r"constant T is not defined; pass --const T=\.\.\."):
        evaluate_constant(parse_expression("T"))
    with pytest.raises(PropertyError, match="needs a model"):
        evaluate_constant(parse_expression('"goal"'))
    with pytest.raises(PropertyError, match="constant expression"):
        evaluate_constant(parse_property("P=? [F a]"), {})


def test_bounds_from_a_parsed_property_evaluate():
    node = parse_property("P>=p [F<=T-1 goal]")
    consts = {"p": 0.9, "T": 11}
    assert evaluate_constant(node.bound.value, consts) == 0.9
    assert evaluate_constant(node.path.bound.upper, consts) == 10

"""mcadas.testing: assert_property / assert_value, the witness path, and the pytest plugin.

Expected numbers by hand: Knuth-Yao's die (P(six) = 1/6, 11/3 expected coin flips, the one
3-step path to six 0 -> 2 -> 6 -> 12 of probability 1/8); the small chains and MDPs below
have their values written next to them.
"""

from __future__ import annotations

import doctest
import math
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import mcadas
from mcadas import Dtmc, Mdp
from mcadas.testing import (PropertyAssertionError, assert_property, assert_value,
                            most_probable_path)

pytest_plugins = ["pytester"]

DIE = mcadas.example_path("die")
ROOT = Path(__file__).resolve().parents[1]


def _loop():
    """0 -> 0 (1/2), goal (1/4), fail (1/4): P(F goal) = 1/2.  Interval iteration with
    absolute precision 0.1 stops after four halvings of the gap at [15/32, 17/32]."""
    return Dtmc(np.array([[0.5, 0.25, 0.25], [0, 1, 0], [0, 0, 1.0]]), initial_states=[0],
                labels={"goal": np.array([False, True, False])})


def _detour():
    """0 -> 1 (0.9) -> 2 -> 3 = goal; 0 -> 3 (0.1).  P(F goal) = 1, P(F<=1 goal) = 0.1."""
    P = np.zeros((4, 4))
    P[0, 1], P[0, 3], P[1, 2], P[2, 3], P[3, 3] = 0.9, 0.1, 1, 1, 1
    return Dtmc(P, initial_states=[0], labels={"goal": np.arange(4) == 3})


def _ladder():
    """States 0, 1 choose safe (next; 1 -> home) or risky (crash 1/2, next 1/2); 2 = home,
    3 = crash.  Pmax(F crash) = 1/2 + 1/2 * 1/2 = 3/4, Pmin = 0."""
    row_state = [0, 0, 1, 1, 2, 3]
    row = [0, 1, 1, 2, 3, 3, 4, 5]
    col = [1, 3, 1, 2, 3, 2, 2, 3]
    prob = [1, 0.5, 0.5, 1, 0.5, 0.5, 1, 1]
    return Mdp.from_arrays(4, row_state, row, col, prob, initial_states=[0],
                           labels={"crash": np.arange(4) == 3},
                           action_labels=["safe", "risky", "safe", "risky", "stay", "stay"])


# ----------------------------------------------------------------------------- assert_property
def test_property_that_holds_returns_the_query_result():
    r = assert_property(DIE, 'P<=0.2 [F "six"]')               # a path is accepted
    assert r.property == 'P=? [F "six"]'
    assert r.value == pytest.approx(1 / 6, abs=1e-12)
    assert assert_property(mcadas.load_model(DIE), 'P>=0.16 [F "six"]',
                           method="elimination").value == pytest.approx(1 / 6, abs=1e-12)
    assert_property(_ladder(), "Pmin<=0 [F crash]")     # exactly 0 (graph precomputation)


def test_value_within_rounding_of_the_threshold_is_undecided_not_guessed():
    # X goal = 0.1 + 0.2: 0.30000000000000004 in floating point, exactly 0.3 over the decimals
    P = np.zeros((4, 4))
    P[0, 1], P[0, 2], P[0, 3], P[1, 1], P[2, 2], P[3, 3] = 0.1, 0.2, 0.7, 1, 1, 1
    m = Dtmc(P, initial_states=[0], labels={"goal": np.array([False, True, True, False])})
    for prop in ('P<=0.3 [X "goal"]', 'P>0.3 [X "goal"]'):
        with pytest.raises(PropertyAssertionError) as e:
            assert_property(m, prop)
        assert e.value.undecided and "within floating-point rounding" in str(e.value)
    assert_property(m, 'P<=0.31 [X "goal"]')


def test_violated_upper_bound_shows_value_threshold_and_witness():
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(DIE, 'P<=0.1 [F "six"]')
    err = e.value
    assert isinstance(err, AssertionError)
    assert err.threshold == 0.1 and not err.undecided
    assert err.witness.states.tolist() == [0, 2, 6, 12]
    assert err.witness.probability == pytest.approx(1 / 8)
    text = str(err)
    assert text.splitlines()[0] == 'P<=0.1 [F "six"] does not hold'
    for piece in ("value:     0.1666666667", "bounds:    [0.1666666667, 0.1666666667]",
                  "threshold: <= 0.1", "violated in 1 of 1 initial state(s): 0 (s=0, d=0)",
                  'most probable path to "six": probability 0.125 in 3 step(s)'):
        assert piece in text, piece
    last = [ln for ln in text.splitlines() if ln.lstrip().startswith("3 ")][0]
    assert last.split() == ["3", "12", "0.5", "s=7,", "d=6", "done", "six"]


def test_constants_and_until():
    assert_property(DIE, 'P<=p [F "six"]', constants={"p": 0.17})
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(DIE, 'P<p [!"done" U "six"]', constants={"p": 0.1})
    assert e.value.threshold == 0.1 and e.value.witness.states.tolist() == [0, 2, 6, 12]


def test_globally_lower_bound_has_a_witness_to_the_complement():
    # P(G !six) = 5/6 < 0.9: the path to six refutes it
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(DIE, 'P>=0.9 [G !"six"]')
    assert "value:     0.8333333333" in str(e.value)
    assert 'most probable path to "six"' in str(e.value)
    assert e.value.witness.states.tolist() == [0, 2, 6, 12]


def test_step_bound_limits_the_witness():
    m = _detour()
    # unbounded: the likeliest path is the detour (0.9), not the direct step (0.1)
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, 'P<=0.95 [F "goal"]')
    assert e.value.witness.states.tolist() == [0, 1, 2, 3]
    assert e.value.witness.probability == pytest.approx(0.9)
    # within one step only the direct one counts: P(F<=1 goal) = 0.1
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, 'P<0.05 [F<=1 "goal"]')
    assert "value:     0.1 " in str(e.value)
    assert e.value.witness.states.tolist() == [0, 3]
    assert e.value.witness.probability == pytest.approx(0.1)
    assert_property(m, 'P<=0.1 [F<=2 "goal"]')                  # still 0.1 within 2 steps
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, 'P<1 [F<=3 "goal"]')                 # 1 within 3 steps
    assert e.value.witness.states.tolist() == [0, 1, 2, 3]


def test_mdp_bound_is_universal_and_the_witness_names_actions():
    m = _ladder()
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, "P<=0.5 [F crash]")
    text = str(e.value)
    assert "value:     0.75" in text
    assert "for all schedulers: the bound is compared with Pmax" in text
    assert e.value.witness.states.tolist() == [0, 3]
    assert e.value.witness.probability == 0.5
    step0 = [ln for ln in text.splitlines() if ln.lstrip().startswith("0 ")][0]
    assert step0.split()[:3] == ["0", "0", "risky"]
    assert_property(m, "Pmin<=0 [F crash]")                     # the safe scheduler
    with pytest.raises(PropertyAssertionError) as e:            # Pmin <= p: no single path
        assert_property(m, "Pmin<0 [F crash]")
    assert e.value.witness is None and "value:     0 " in str(e.value)
    with pytest.raises(PropertyAssertionError) as e:            # Pmin(G !crash) = 1/4
        assert_property(m, 'P>=0.5 [G !crash]')
    assert e.value.witness.states.tolist() == [0, 3]
    assert_property(m, "P<=0.75 [F crash]")
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, "P>=0.1 [F crash]")                  # compares Pmin = 0
    assert "compared with Pmin" in str(e.value) and e.value.witness is None


def test_several_initial_states_name_the_violating_one():
    P = np.zeros((4, 4))
    P[0, 2], P[0, 3], P[1, 2], P[1, 3], P[2, 2], P[3, 3] = 0.2, 0.8, 0.6, 0.4, 1, 1
    m = Dtmc(P, initial_states=[0, 1], labels={"bad": np.arange(4) == 2})
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, 'P<=0.5 [F "bad"]')                  # 0.2 from 0, 0.6 from 1
    text = str(e.value)
    assert "violated in 1 of 2 initial state(s): 1" in text
    assert "value:     [0.2, 0.6] over 2 initial states" in text
    assert e.value.witness.states.tolist() == [1, 2]


def test_interval_straddling_the_threshold_is_undecided():
    m = _loop()
    opts = dict(method="interval", precision=0.1, relative=False)
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(m, 'P<=0.5 [F "goal"]', **opts)
    assert e.value.undecided and e.value.witness is None
    text = str(e.value)
    assert text.splitlines()[0] == 'P<=0.5 [F "goal"] is undecided'
    assert "bounds:    [0.46875, 0.53125]" in text and "tighten precision=" in text
    assert_property(m, 'P<=0.6 [F "goal"]', **opts)            # the whole interval is below
    with pytest.raises(PropertyAssertionError, match="does not hold"):
        assert_property(m, 'P<=0.4 [F "goal"]', **opts)
    # plain value iteration gives no guarantee: never a pass
    with pytest.raises(PropertyAssertionError, match="only estimated"):
        assert_property(m, 'P<=0.6 [F "goal"]', method="value", precision=0.1)


def test_rewards_and_other_boolean_formulas():
    assert_property(DIE, 'R{"coin_flips"}<=3.67 [F "done"]')      # 11/3
    with pytest.raises(PropertyAssertionError, match="threshold: < 3.5"):
        assert_property(DIE, 'R{"coin_flips"}<3.5 [F "done"]')
    assert_property(DIE, '"init" => P>=0.1 [F "six"]')
    with pytest.raises(PropertyAssertionError) as e:
        assert_property(DIE, '"init" => P>=0.2 [F "six"]')
    assert "fails in 1 of 1 initial state(s): 0 (s=0, d=0)" in str(e.value)
    with pytest.raises(TypeError, match="use assert_value"):
        assert_property(DIE, 'P=? [F "six"]')


# ----------------------------------------------------------------------------- assert_value
def test_value_within_tolerance():
    r = assert_value(DIE, 'P=? [F "six"]', 1 / 6, abs=1e-9)
    assert r.value == pytest.approx(1 / 6)
    assert_value(DIE, 'R{"coin_flips"}=? [F "done"]', 11 / 3, rel=1e-9)
    assert_value(DIE, 'P=? [F<=T "six"]', 1 / 8, constants={"T": 3})
    assert_value(_ladder(), "Pmax=? [F crash]", 0.75)
    assert_value(_ladder(), "Pmin=? [F crash]", 0.0)
    # R until six: six is missed with probability 5/6, so the expectation diverges
    assert_value(DIE, 'R{"coin_flips"}=? [F "six"]', math.inf)


def test_value_off_shows_interval_and_tolerance():
    with pytest.raises(PropertyAssertionError) as e:
        assert_value(DIE, 'P=? [F "six"]', 0.17, abs=1e-3)
    text = str(e.value)
    assert e.value.expected == 0.17
    assert "expected:  0.17 \u00b1 0.001, i.e. [0.169, 0.171]" in text
    assert "off by -0.003333333333" in text                    # 1/6 - 0.17
    with pytest.raises(PropertyAssertionError, match="expected 5 "):
        assert_value(DIE, 'R{"coin_flips"}=? [F "six"]', 5)
    with pytest.raises(PropertyAssertionError):
        assert_value(DIE, 'R{"coin_flips"}=? [F "done"]', math.inf)


def test_the_whole_interval_must_lie_within_the_tolerance():
    m = _loop()
    opts = dict(method="interval", precision=0.1, relative=False)  # [0.46875, 0.53125]
    assert_value(m, 'P=? [F "goal"]', 0.5, abs=0.04, **opts)
    with pytest.raises(PropertyAssertionError) as e:
        assert_value(m, 'P=? [F "goal"]', 0.5, abs=0.01, **opts)
    assert "bounds:    [0.46875, 0.53125]" in str(e.value)
    assert "overlaps the tolerance but is not inside it" in str(e.value)
    assert_value(m, 'P=? [F "goal"]', 0.5, abs=1e-9)            # the default solver is exact
    with pytest.raises(PropertyAssertionError, match="only estimated"):
        assert_value(m, 'P=? [F "goal"]', 0.4375, abs=0.1, method="value", precision=0.1)


def test_default_tolerance_is_pytest_approx():
    m = _loop()
    assert_value(m, 'P=? [F "goal"]', 0.5 * (1 + 0.9e-6))
    with pytest.raises(PropertyAssertionError, match=r"\u00b1 5.0000055e-07"):
        assert_value(m, 'P=? [F "goal"]', 0.5 * (1 + 1.1e-6))
    with pytest.raises(PropertyAssertionError):                 # only abs: no relative part
        assert_value(m, 'P=? [F "goal"]', 0.5 * (1 + 0.9e-6), abs=1e-9)
    with pytest.raises(TypeError, match="assert_property"):
        assert_value(DIE, 'P<=0.2 [F "six"]', 1)
    with pytest.raises(mcadas.UnsupportedError, match="not a filter"):
        assert_value(DIE, 'filter(max, P=? [F "six"])', 1)


# ----------------------------------------------------------------------------- witness
def test_most_probable_path_edge_cases():
    m = _detour()
    goal = np.arange(4) == 3
    p = most_probable_path(m, 3, goal)
    assert p.states.tolist() == [3] and p.steps == 0 and p.probability == 1.0
    assert most_probable_path(m, 0, goal, max_steps=0) is None
    nowhere = np.zeros(4, bool)
    assert most_probable_path(m, 0, nowhere) is None
    # forbidding state 1 leaves the direct step
    p = most_probable_path(m, 0, goal, allowed=np.array([True, False, True, True]))
    assert p.states.tolist() == [0, 3] and p.rows.tolist() == [0]


def test_witness_on_a_long_chain_is_vectorised_and_exact():
    n = 20_000               # 0 -> 1 -> ... -> n-1, each step 0.999 (else to the sink n)
    src = np.concatenate([np.arange(n - 1), np.arange(n - 1), [n - 1, n]])
    dst = np.concatenate([np.arange(1, n), np.full(n - 1, n), [n - 1, n]])
    prob = np.concatenate([np.full(n - 1, 0.999), np.full(n - 1, 0.001), [1, 1]])
    m = Dtmc.from_arrays(n + 1, src, dst, prob, initial_states=[0])
    end = np.arange(n + 1) == n - 1
    p = most_probable_path(m, 0, end)
    assert p.steps == n - 1 and p.probability == pytest.approx(0.999 ** (n - 1), rel=1e-9)
    assert most_probable_path(m, 0, end, max_steps=n - 2) is None


def test_doctests_of_mcadas_testing():
    import mcadas.testing

    res = doctest.testmod(mcadas.testing, verbose=False)
    assert res.attempted >= 4 and res.failed == 0


# ----------------------------------------------------------------------------- the plugin
FAILING = '''
import mcadas
from mcadas.testing import assert_property, assert_value

DIE = mcadas.example_path("die")


def test_ok():
    assert_value(DIE, 'P=? [F "six"]', 1 / 6, abs=1e-9)


def test_bad():
    # a comment line that only a long traceback shows
    assert_property(DIE, 'P<=0.1 [F "six"]')
'''


@pytest.fixture
def inner(pytester, monkeypatch):
    """A pytester run that loads plugins only when asked (-p), wherever mcadas is installed."""
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    pytester.makepyfile(test_die=FAILING)
    return pytester


def test_plugin_prints_a_short_readable_failure(inner):
    res = inner.runpytest("-p", "mcadas.testing.plugin", "-rf")
    res.assert_outcomes(passed=1, failed=1)
    res.stdout.fnmatch_lines([
        "*test_die.py:13: in test_bad",
        "    assert_property(DIE, 'P<=0.1 ?F \"six\"?')",          # ? = [ and ] (fnmatch)
        "E   mcadas.testing.PropertyAssertionError: P<=0.1 ?F \"six\"? does not hold",
        "E     value:     0.1666666667 (*)",
        "E     threshold: <= 0.1",
        "E     most probable path to \"six\": probability 0.125 in 3 step(s)",
        "E       3     12     0.5      s=7, d=6   done six",
        "*FAILED test_die.py::test_bad - mcadas.testing.PropertyAssertionError: P<=0.1*",
    ])
    res.stdout.no_fnmatch_line("*a comment line that only a long traceback shows*")
    res.stdout.no_fnmatch_line("*raise PropertyAssertionError*")     # no mcadas frames


def test_without_the_plugin_the_traceback_is_long(inner):
    res = inner.runpytest("-rf")
    res.assert_outcomes(passed=1, failed=1)
    res.stdout.fnmatch_lines(["*a comment line that only a long traceback shows*",
                              "E*mcadas.testing.PropertyAssertionError: P<=0.1*"])
    res.stdout.no_fnmatch_line("*raise PropertyAssertionError*")     # __tracebackhide__


def test_plugin_respects_an_explicit_tb_option(inner):
    res = inner.runpytest("-p", "mcadas.testing.plugin", "--tb=long")
    res.assert_outcomes(passed=1, failed=1)
    res.stdout.fnmatch_lines(["*a comment line that only a long traceback shows*"])


def test_plugin_leaves_other_failures_alone(pytester, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    pytester.makepyfile(test_plain="""
        def test_plain():
            x = 1
            # only a long traceback shows this
            assert x == 2
    """)
    res = pytester.runpytest("-p", "mcadas.testing.plugin")
    res.assert_outcomes(failed=1)
    res.stdout.fnmatch_lines(["*only a long traceback shows this*"])


def test_plugin_is_registered_as_a_pytest11_entry_point():
    tomllib = pytest.importorskip("tomllib", reason="tomllib needs Python 3.11")
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["entry-points"]["pytest11"] == {"mcadas": "mcadas.testing.plugin"}
    assert "pandas>=1.5" in data["project"]["optional-dependencies"]["test"]


def test_installed_entry_point_loads_the_plugin(pytestconfig):
    eps = [ep for ep in metadata.entry_points(group="pytest11") if ep.name == "mcadas"]
    if not eps:
        pytest.skip("the installed mcadas metadata has no pytest11 entry point (installed "
                    "before it was added): pip install -e . to refresh it")
    assert eps[0].value == "mcadas.testing.plugin"
    if "PYTEST_DISABLE_PLUGIN_AUTOLOAD" not in __import__("os").environ:
        assert pytestconfig.pluginmanager.get_plugin("mcadas") is sys.modules[
            "mcadas.testing.plugin"]

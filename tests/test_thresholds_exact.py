"""Thresholds are never decided by rounding (issue 9): a state whose three successors of
probability 0.16666666666666666 sum to 0.5000000000000001 in floating point does not satisfy
P>0.5 [X "goal"]; over the file's decimals the sum is 0.49999999999999998.  Storm's exact
mode is the oracle where stormpy is installed."""

from fractions import Fraction

import numpy as np
import pytest

import mcadas
from mcadas.engine.exact import exact_next, exact_probability, exact_until
from mcadas.errors import NumericalError, UndecidedError

SIXTH = "0.16666666666666666"
TINY = "0.00000000000000002"   # 3 * SIXTH + 0.5 + TINY = 1 exactly

# state 0: successors 0.17 + 0.28 + 0.05 into "goal": 0.5000000000000001 in floating point,
#          exactly 1/2 over the decimals (P>0.5 [X goal] is false, rounding says true)
# state 5: the three successors of 0.16666666666666666 into "goal": the row sums to
#          0.9999999999999999 in floating point, so the model normalises it (to
#          0.16666666666666669 each), and P(X goal) comes out as 0.5; over the decimals
#          it is 0.49999999999999998 (P>=0.5 [X goal] is false, rounding says true)
DRN = f"""// issue 9: thresholds decided by rounding
@type: DTMC
@parameters

@reward_models

@nr_states
7
@nr_choices
7
@model
state 0 init
\taction 0
\t\t1 : 0.17
\t\t2 : 0.28
\t\t3 : 0.05
\t\t4 : 0.5
state 1 goal
\taction 0
\t\t1 : 1
state 2 goal
\taction 0
\t\t2 : 1
state 3 goal
\taction 0
\t\t3 : 1
state 4
\taction 0
\t\t4 : 1
state 5
\taction 0
\t\t1 : {SIXTH}
\t\t2 : {SIXTH}
\t\t3 : {SIXTH}
\t\t4 : 0.5
\t\t6 : {TINY}
state 6
\taction 0
\t\t6 : 1
"""

HALF = Fraction(17, 100) + Fraction(28, 100) + Fraction(5, 100)
SIXTHS = 3 * Fraction(SIXTH)        # 0.49999999999999998


@pytest.fixture()
def drn(tmp_path):
    path = tmp_path / "sixths.drn"
    path.write_text(DRN)
    return path


def test_rounding_gets_both_states_wrong_and_the_decimals_are_exact():
    assert 0.17 + 0.28 + 0.05 == 0.5000000000000001 and HALF == Fraction(1, 2)
    x = float(SIXTH)
    assert x + x + x == 0.5 and SIXTHS == Fraction(49999999999999998, 10 ** 17)
    assert exact_probability(x) == Fraction(SIXTH)
    assert exact_probability(0.17) == Fraction(17, 100)


def test_the_floating_point_values_are_what_rounding_gives(drn):
    m = mcadas.load_model(drn)
    v = mcadas.check(m, 'P=? [X "goal"]').values
    assert v[0] == 0.5000000000000001 and v[5] == 0.5


def test_nested_next_threshold_is_decided_exactly(drn):
    m = mcadas.load_model(drn)
    r = mcadas.check(m, 'P=? [F P>0.5 [X "goal"]]')
    # state 0 does not satisfy P>0.5 [X goal]; the goal states do: P(F goal) from 0 = 1/2
    assert r.value == pytest.approx(0.5, abs=1e-15)           # 1.0 when rounding decided
    inner = mcadas.check(m, 'P>0.5 [X "goal"]')
    assert inner.values.tolist() == [False, True, True, True, False, False, False]
    assert any("exact rational" in n for n in inner.notes)
    ge = mcadas.check(m, 'P>=0.5 [X "goal"]')
    assert ge.values.tolist() == [True, True, True, True, False, False, False]
    assert mcadas.check(m, 'P<0.5 [X "goal"]').values.tolist() == \
        [False, False, False, False, True, True, True]


def test_unbounded_reachability_threshold_is_decided_exactly(drn):
    m = mcadas.load_model(drn)
    r = mcadas.check(m, 'P>=0.5 [F "goal"]')
    assert r.values.tolist() == [True, True, True, True, False, False, False]
    assert mcadas.check(m, 'P>0.5 [F "goal"]').values.tolist() == \
        [False, True, True, True, False, False, False]
    # G is the dual: P(G !goal) = 1/2 at 0, 0.50000000000000002 at 5
    assert mcadas.check(m, 'P>0.5 [G !"goal"]').values.tolist() == \
        [False, False, False, False, True, True, True]


def test_what_exact_arithmetic_does_not_cover_is_reported_undecided(drn):
    m = mcadas.load_model(drn)
    with pytest.raises(UndecidedError) as e:
        mcadas.check(m, 'P>0.5 [F<=1 "goal"]')
    msg = str(e.value)
    assert """'P>0.5 [F<=1 "goal"]' is undecided at state 0""" in msg
    assert "2 such states" in msg
    assert e.value.state == 0 and e.value.threshold == 0.5
    assert isinstance(e.value, NumericalError)


def test_far_from_the_threshold_nothing_changes(drn):
    m = mcadas.load_model(drn)
    r = mcadas.check(m, 'P>0.4 [X "goal"]')
    assert r.values.tolist() == [True, True, True, True, False, True, False]
    assert not r.notes


def test_exact_helpers_by_hand(drn):
    m = mcadas.load_model(drn)
    goal = m.labels["goal"]
    assert exact_next(m, goal, np.array([0, 5, 4])) == [HALF, SIXTHS, Fraction(0)]
    assert exact_until(m, np.ones(7, bool), goal, np.array([0, 1, 4, 5])) == \
        [HALF, Fraction(1), Fraction(0), SIXTHS]


def test_storm_exact_agrees(drn):
    pytest.importorskip("stormpy")
    from storm_util import storm_build_drn, storm_values
    sm = storm_build_drn(drn, exact=True)
    m = mcadas.load_model(drn)
    for prop in ('P>0.5 [X "goal"]', 'P>=0.5 [X "goal"]', 'P>=0.5 [F "goal"]',
                 'P>0.5 [G !"goal"]'):
        theirs = storm_values(sm, prop)
        ours = mcadas.check(m, prop).values
        assert ours.tolist() == theirs.tolist(), prop
    for prop in ('P=? [F P>0.5 [X "goal"]]', 'P=? [F P>=0.5 [X "goal"]]'):
        theirs = storm_values(sm, prop)
        ours = mcadas.check(m, prop).values
        assert np.allclose(ours, theirs, atol=1e-15, rtol=0), prop


MDP_DRN = """// an MDP: choice a reaches goal with 0.17 + 0.28 + 0.05 (0.5000000000000001 in floating
// point, 1/2 exactly), choice b with 0.4
@type: MDP
@parameters

@reward_models

@nr_states
5
@nr_choices
6
@model
state 0 init
\taction a
\t\t1 : 0.17
\t\t2 : 0.28
\t\t3 : 0.05
\t\t4 : 0.5
\taction b
\t\t1 : 0.4
\t\t4 : 0.6
state 1 goal
\taction 0
\t\t1 : 1
state 2 goal
\taction 0
\t\t2 : 1
state 3 goal
\taction 0
\t\t3 : 1
state 4
\taction 0
\t\t4 : 1
"""


def test_mdp_thresholds_are_decided_by_exact_policy_iteration(tmp_path):
    path = tmp_path / "m.drn"
    path.write_text(MDP_DRN)
    m = mcadas.load_model(path)
    assert mcadas.check(m, 'Pmax=? [F "goal"]').value == 0.5000000000000001
    assert mcadas.check(m, 'Pmax>0.5 [F "goal"]').value is False
    assert mcadas.check(m, 'Pmax>=0.5 [F "goal"]').value is True
    assert mcadas.check(m, 'Pmax>0.5 [X "goal"]').value is False
    # universal bound: P<0.5 compares Pmax = 1/2, so it is false
    assert mcadas.check(m, 'P<0.5 [F "goal"]').value is False
    assert exact_until(m, np.ones(5, bool), m.labels["goal"], np.array([0]), opt="max") == \
        [Fraction(1, 2)]
    assert exact_until(m, np.ones(5, bool), m.labels["goal"], np.array([0]), opt="min") == \
        [Fraction(2, 5)]
    if _has_stormpy():   # Storm's exact mode agrees (when installed)
        from storm_util import storm_build_drn, storm_values
        sm = storm_build_drn(path, exact=True)
        for prop in ('Pmax>0.5 [F "goal"]', 'Pmax>=0.5 [F "goal"]', 'Pmax>0.5 [X "goal"]'):
            assert mcadas.check(m, prop).values.tolist() == storm_values(sm, prop).tolist()


def _has_stormpy() -> bool:
    try:
        import stormpy  # noqa: F401
    except ImportError:
        return False
    return True

"""Cumulative rewards over long horizons (R [C<=k] with k up to 10^6 and beyond): the
iteration stops early with certified bounds (engine.cumulative); every expected value below
is computed by hand (closed forms in k, exact rational arithmetic), or, for random models,
by stepping all k Bellman steps."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse as sp

import mcadas
from mcadas.engine import SolverEnv, cumulative_rewards
from mcadas.engine.cumulative import FIRST_CHECK
from mcadas.engine.solvers import bounded_iterate
from mcadas.engine.system import make_system
from mcadas.models import Dtmc, Mdp, RewardModel


def _contains(r, s, exact, rel=1e-6):
    """The result's bounds contain the exact value (up to rounding) and meet ``rel``."""
    lo, up, v = float(r.lower[s]), float(r.upper[s]), float(exact)
    slack = 1e-12 * max(1.0, abs(v))
    assert lo - slack <= v <= up + slack, (lo, v, up)
    assert up - lo <= rel * abs(v) + 1e-300
    assert r.values[s] == pytest.approx(v, rel=rel)


# --------------------------------------------------------------------------- DTMCs
def _mixed_chain():
    """s0 (reward 2) -> s1 w.p. 1/2, s2 w.p. 1/4, s3 w.p. 1/4; s1 loops with reward 1; s2 is
    absorbing without reward; s3 (reward 1) and s4 (reward 3) alternate (period 2).  The
    total reward is infinite in s0, s1, s3, s4 and 0 in s2."""
    P = np.zeros((5, 5))
    P[0, 1], P[0, 2], P[0, 3] = 0.5, 0.25, 0.25
    P[1, 1] = P[2, 2] = P[3, 4] = P[4, 3] = 1.0
    rew = np.array([2.0, 1.0, 0.0, 1.0, 3.0])
    return Dtmc(sp.csr_matrix(P), initial_states=[0], rewards={"r": RewardModel(state=rew)})


def _mixed_exact(k):
    """By hand: x_k(s1) = k, x_k(s2) = 0, x_k(s3) = 2k (k even) or 2k - 1 (k odd),
    x_k(s4) = 2k (even) or 2k + 1 (odd), x_k(s0) = 2 + x_{k-1}(s1)/2 + x_{k-1}(s3)/4."""
    def s3(j):
        return 2 * j if j % 2 == 0 else 2 * j - 1

    def s4(j):
        return 2 * j if j % 2 == 0 else 2 * j + 1
    s0 = 2 + Fraction(k - 1, 2) + Fraction(s3(k - 1), 4)
    return [s0, k, 0, s3(k), s4(k)]


@pytest.mark.parametrize("k", [10**6, 10**6 + 1, 10**9 + 7])
def test_mixed_gains_and_a_periodic_class_with_infinite_total(k):
    m = _mixed_chain()
    r = cumulative_rewards(m, m.rewards["r"].per_row(m.row_state), k)
    want = _mixed_exact(k)
    for s in range(5):
        _contains(r, s, want[s])
    assert r.iterations < 10_000          # stopped early, with its bounds
    assert r.method == "bounded (extrapolated)"


def test_small_horizons_still_step_exactly():
    m = _mixed_chain()
    rew = m.rewards["r"].per_row(m.row_state)
    for k in (1, 2, 7, FIRST_CHECK):
        r = cumulative_rewards(m, rew, k)
        assert r.accuracy == "exact" and r.method == "bounded"
        assert [Fraction(v) for v in r.values] == _mixed_exact(k)


def test_finite_total_reward_is_the_upper_bound():
    # s0 loops w.p. 0.999 (reward 1 per step), else absorbing s1: x_k = 1000 (1 - 0.999^k);
    # the total reward 1000 bounds it from above, and x_t from below
    P = sp.csr_matrix(np.array([[0.999, 0.001], [0.0, 1.0]]))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.array([1.0, 0.0]))})
    r = cumulative_rewards(m, m.rewards["r"].per_row(m.row_state), 10**6)
    assert r.accuracy == "bounded"
    exact = 1000 * (1 - 0.999 ** 10**6)        # 0.999^(10^6) ~ e^-1000.5: 1000 in doubles
    _contains(r, 0, exact)
    assert float(r.upper[0]) <= 1000 * (1 + 1e-9)  # not above the total reward
    assert r.values[1] == r.lower[1] == r.upper[1] == 0
    assert r.iterations < 60_000


def test_an_exact_fixpoint_stops_exactly():
    # s0 (reward 1) -> s1, absorbing without reward: x_t = (1, 0) for every t >= 1
    P = sp.csr_matrix(np.array([[0.0, 1.0], [0.0, 1.0]]))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.array([1.0, 0.0]))})
    r = cumulative_rewards(m, m.rewards["r"].per_row(m.row_state), 10**12)
    assert r.accuracy == "exact" and r.values.tolist() == [1.0, 0.0]
    assert r.iterations == 2


def test_a_constant_gain_is_extrapolated_exactly():
    # a 3-cycle with reward 1 everywhere: x_k = k in every state
    P = sp.csr_matrix(np.roll(np.eye(3), 1, axis=1))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.ones(3))})
    k = 123_456_789 * 12
    r = cumulative_rewards(m, m.rewards["r"].per_row(m.row_state), k)
    assert r.accuracy == "exact" and r.values.tolist() == [float(k)] * 3


# --------------------------------------------------------------------------- MDPs
def _choice_mdp():
    """s0 chooses a: -> s1 or s2 (1/2 each); b: -> s3; c: reward 10, -> s2.  s1 loops with
    reward 1, s2 is absorbing without reward, s3 loops with reward 0.4.
    By hand: Rmax [C<=k] (s0) = max((k-1)/2, 0.4 (k-1), 10) and
    Rmin [C<=k] (s0) = min((k-1)/2, 0.4 (k-1), 10)."""
    rows = [[0, .5, .5, 0], [0, 0, 0, 1], [0, 0, 1, 0],      # s0: a, b, c
            [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]        # s1, s2, s3
    action = np.array([0, 0, 10, 1, 0, 0.4])
    return Mdp(sp.csr_matrix(np.array(rows)), group_starts=[0, 3, 4, 5, 6],
               initial_states=[0], rewards={"r": RewardModel(action=action)})


@pytest.mark.parametrize("k", [10**6, 10**6 + 3])
def test_mdp_rmax_and_rmin_by_hand(k):
    m = _choice_mdp()
    rew = m.rewards["r"].per_row(m.row_state)
    a, b, c = Fraction(k - 1, 2), Fraction(2, 5) * (k - 1), Fraction(10)
    hi = cumulative_rewards(m, rew, k, opt="max")
    lo = cumulative_rewards(m, rew, k, opt="min")
    _contains(hi, 0, max(a, b, c))
    _contains(lo, 0, min(a, b, c))
    for r in (hi, lo):
        _contains(r, 1, k)
        _contains(r, 3, Fraction(2, 5) * k)
        assert r.values[2] == 0
        assert r.iterations < 10_000


def test_mdp_the_optimal_choice_switches_with_the_horizon():
    # s0: a pays 1 now and stops (-> absorbing s2); b -> s1, which pays 0.01 per step.
    # Rmax [C<=k] (s0) = max(1, 0.01 (k-1)): a for k <= 101, b beyond.
    rows = [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 0, 1]]
    m = Mdp(sp.csr_matrix(np.array(rows, float)), group_starts=[0, 2, 3, 4],
            initial_states=[0], rewards={"r": RewardModel(action=np.array([1, 0, .01, 0]))})
    rew = m.rewards["r"].per_row(m.row_state)
    for k in (90, 101, 102, 5000, 10**7):
        r = cumulative_rewards(m, rew, k, opt="max")
        _contains(r, 0, max(Fraction(1), Fraction(k - 1, 100)))


# --------------------------------------------------------------------------- against stepping
def _random(rng, n, mdp):
    rows, gs = [], [0]
    for s in range(n):
        for _ in range(int(rng.integers(1, 3)) if mdp else 1):
            succ = rng.choice(n, size=int(rng.integers(1, 4)), replace=False)
            w = rng.random(succ.size)
            row = np.zeros(n)
            row[succ] = w / w.sum()
            rows.append(row)
        gs.append(len(rows))
    P = sp.csr_matrix(np.array(rows))
    rew = np.where(rng.random(len(rows)) < 0.4, rng.random(len(rows)), 0.0)
    if mdp:
        return Mdp(P, group_starts=gs, initial_states=[0],
                   rewards={"r": RewardModel(action=rew)})
    return Dtmc(P, initial_states=[0], rewards={"r": RewardModel(action=rew)})


@pytest.mark.parametrize("seed", range(12))
def test_random_models_against_all_k_steps(seed):
    rng = np.random.default_rng(seed)
    mdp = seed % 2 == 1
    m = _random(rng, int(rng.integers(3, 25)), mdp)
    rew = m.rewards["r"].per_row(m.row_state)
    k = 6000
    for opt in (("min", "max") if mdp else (None,)):
        system = make_system(m, np.ones(m.n_states, bool), np.zeros(m.n_states), rew)
        x, _ = bounded_iterate(system, opt, k, np.zeros(m.n_states), False)
        r = cumulative_rewards(m, rew, k, opt=opt, env=SolverEnv(precision=1e-9))
        tol = 1e-11 * np.maximum(1.0, np.abs(x))
        assert (r.lower <= x + tol).all() and (x <= r.upper + tol).all()
        assert (r.upper - r.lower <= 1e-9 * np.abs(x) + tol).all()


# --------------------------------------------------------------------------- through check
def test_check_reports_the_bounds_and_a_scheduler_still_steps():
    m = _choice_mdp()
    r = mcadas.check(m, 'R{"r"}max=? [C<=1000000]')
    # the growth rates are exactly 1/2 and 0.4 here, so the bounds even coincide
    assert r.accuracy in ("exact", "bounded") and "extrapolated" in r.method
    assert r.iterations < 10_000
    assert r.value_lower <= 999_999 / 2 <= r.value_upper
    assert r.value == pytest.approx(999_999 / 2, rel=1e-6)
    assert mcadas.check(m, 'R{"r"}max>=450000 [C<=1000000]').value is True
    # the step-dependent scheduler needs every step's choices: k steps, exact
    s = mcadas.check(m, 'R{"r"}max=? [C<=300]', scheduler=True)
    assert s.accuracy == "exact" and s.value == 299 / 2


# ------------------------------------------------- step-bounded reachability, long horizons
def _leaky_loop():
    """s0 stays w.p. 99/100, reaches goal (s1) w.p. 3/500 and fail (s2) w.p. 1/250:
    P(F<=k goal) = 3/5 (1 - (99/100)^k) by hand."""
    P = np.zeros((3, 3))
    P[0, 0], P[0, 1], P[0, 2] = 0.99, 0.006, 0.004
    P[1, 1] = P[2, 2] = 1.0
    return Dtmc(sp.csr_matrix(P), initial_states=[0],
                labels={"goal": np.array([False, True, False])})


def test_long_step_bounds_stop_once_certified_bounds_meet():
    from mcadas.engine.probabilities import LONG_STEP_BOUND
    m = _leaky_loop()
    k = 10**6
    r = mcadas.check(m, f'P=? [F<={k} "goal"]')
    # 0.99^(10^6) underflows: the exact value is 3/5 in doubles
    assert r.lower[0] <= 0.6 <= r.upper[0] and r.upper[0] - r.lower[0] <= 1e-6 * 0.6
    assert r.value == pytest.approx(0.6, rel=1e-6)
    assert r.accuracy == "bounded"
    assert r.iterations < 10_000
    # at or below the threshold: exactly k steps, exact
    r = mcadas.check(m, f'P=? [F<={LONG_STEP_BOUND} "goal"]')
    assert r.accuracy == "exact" and r.iterations == LONG_STEP_BOUND
    assert r.value == pytest.approx(0.6 * (1 - 0.99 ** LONG_STEP_BOUND), rel=1e-12)


def test_long_step_bounds_on_an_mdp_with_min_and_max():
    # s0: "a" is the leaky loop above (3/5 (1 - 0.99^k), 3/5 in doubles at k = 10^6), "b"
    # goes to goal or fail w.p. 1/2 each at once: Pmax = 3/5 and Pmin = 1/2 by hand.
    P = sp.csr_matrix(np.array([[0.99, 0.006, 0.004], [0.0, 0.5, 0.5],
                                [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    m = Mdp(P, group_starts=[0, 2, 3, 4], initial_states=[0],
            labels={"goal": np.array([False, True, False])})
    for q, want in (("Pmax", 0.6), ("Pmin", 0.5)):
        r = mcadas.check(m, f'{q}=? [F<=1000000 "goal"]')
        assert r.lower[0] <= want <= r.upper[0] and r.upper[0] - r.lower[0] <= 1e-6 * want
        assert r.iterations < 10_000
    # with a scheduler asked for, every step is taken (its choices depend on the step):
    # by hand V_1 = 1/2 ("b"), V_j = 0.99 V_(j-1) + 0.006 ("a") = 0.6 - 0.1 * 0.99^(j-1)
    r = mcadas.check(m, 'Pmax=? [F<=5000 "goal"]', scheduler=True)
    assert r.iterations == 5000 and r.accuracy == "exact"
    assert r.value == pytest.approx(0.6 - 0.1 * 0.99 ** 4999, rel=1e-12)


def test_long_step_bounds_with_a_lower_step_bound():
    # F[2, 10^6]: two steps in s0 first (stays w.p. 0.99^2 and then the loop's limit; from
    # goal, two steps keep it in goal): P = 0.99^2 * 3/5 + (0.006 + 0.99 * 0.006) * 1
    m = _leaky_loop()
    r = mcadas.check(m, 'P=? [F[2,1000000] "goal"]')
    want = 0.99 ** 2 * 0.6 + 0.006 + 0.99 * 0.006
    assert r.lower[0] <= want + 1e-15 and want - 1e-15 <= r.upper[0]
    assert r.value == pytest.approx(want, rel=1e-6)

"""The numeric engines on small models with exact answers (design/algorithms.md section 13),
under every method, plus scheduler re-checks on the induced DTMC."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse as sp

from mcadas.engine import (SolverEnv, bounded_until_probabilities, cumulative_rewards,
                           instantaneous_rewards, long_run_rewards, next_probabilities,
                           reachability_probabilities, reachability_rewards,
                           steady_state_probabilities, total_rewards, until_probabilities)
from mcadas.engine import graph
from mcadas.errors import NotConvergedError, UnsupportedError
from mcadas.models import Dtmc, ModelBuilder, RewardModel

ALL = ["auto", "acyclic", "topological", "interval", "value", "gauss-seidel", "policy"]
ESTIMATES = ("value", "gauss-seidel")
DTMC_ALL = ALL + ["linear", "elimination"]
CYCLIC = ["auto", "topological", "interval", "value", "gauss-seidel", "policy"]


def mdp(spec, init="s0", rewards=None):
    """spec: {state: [(action, {succ: prob}), ...]}; rewards: {(state, action): r}."""
    b = ModelBuilder("mdp")
    for s, choices in spec.items():
        for a, dist in choices:
            b.add_choice(s, dist, action=a, reward=(rewards or {}).get((s, a), 0.0))
    return b, b.build(initial=init)


def mask(b, m, *names):
    x = np.zeros(m.n_states, bool)
    for n in names:
        x[b.state(n)] = True
    return x


def close(res_values, expected, tol=1e-6):
    return np.allclose(res_values, expected, atol=tol, rtol=0)


def check_scheduler(model, res, target, expected_init, tol=1e-6):
    d = model.induced_dtmc(res.scheduler)
    got = reachability_probabilities(d, target).values[model.initial_states[0]]
    assert got == pytest.approx(expected_init, abs=tol)


def env(method):
    return SolverEnv(method=method)


def _skip_if_inapplicable(method, model):
    """The acyclic method refuses cyclic models by design (tested separately)."""
    return method == "acyclic"


# ------------------------------------------------------------------------------ T1
@pytest.mark.parametrize("method", DTMC_ALL)
def test_t1_dtmc_until_and_qualitative_sets(method):
    P = sp.csr_matrix(np.array([[0, .5, .5, 0], [0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0])
    phi = np.array([1, 1, 0, 0], bool)
    psi = np.array([0, 0, 0, 1], bool)
    r = until_probabilities(m, phi, psi, env=env(method))
    assert r.values.tolist() == [0.5, 1.0, 0.0, 1.0]
    assert graph.prob0(m, phi, psi).tolist() == [False, False, True, False]
    assert graph.prob1(m, phi, psi).tolist() == [False, True, False, True]
    assert reachability_probabilities(m, psi, env=env(method)).values.tolist() == [1, 1, 1, 1]


# ------------------------------------------------------------------------------ T2
@pytest.mark.parametrize("method", ALL)
def test_t2_end_component_trap(method):
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"g": .5, "x": .5})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    g = mask(b, m, "g")
    rmax = reachability_probabilities(m, g, opt="max", env=env(method), scheduler=True)
    rmin = reachability_probabilities(m, g, opt="min", env=env(method), scheduler=True)
    s0 = b.state("s0")
    assert rmax.values[s0] == pytest.approx(0.5, abs=1e-6)
    assert rmin.values[s0] == 0.0
    assert rmax.scheduler.choices[s0] == 1      # must pick b
    check_scheduler(m, rmax, g, 0.5)
    check_scheduler(m, rmin, g, 0.0)
    assert rmax.lower[s0] <= 0.5 <= rmax.upper[s0] or method in ESTIMATES


def test_t2_interval_iteration_without_collapse_cannot_converge():
    """The upper sequence sticks at 1 on an uncollapsed end component (why we collapse)."""
    from mcadas.engine.solvers import interval_iteration
    from mcadas.engine.system import make_system
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"g": .5, "x": .5})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    maybe = mask(b, m, "s0")
    system = make_system(m, maybe, mask(b, m, "g").astype(float))
    with pytest.raises(NotConvergedError):
        interval_iteration(system, "max", np.zeros(1), np.ones(1),
                           SolverEnv(max_iterations=200))


# ------------------------------------------------------------------------------ T3
@pytest.mark.parametrize("method", CYCLIC)
def test_t3_exit_at_another_state(method):
    b, m = mdp({"s0": [("a", {"s1": 1}), ("b", {"g": .5, "x": .5})],
                "s1": [("c", {"s0": 1}), ("d", {"g": .9, "x": .1})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    g = mask(b, m, "g")
    r = reachability_probabilities(m, g, opt="max", env=env(method), scheduler=True)
    assert r.values[b.state("s0")] == pytest.approx(0.9, abs=1e-6)
    assert r.values[b.state("s1")] == pytest.approx(0.9, abs=1e-6)
    check_scheduler(m, r, g, 0.9)
    rmin = reachability_probabilities(m, g, opt="min", env=env(method))
    assert rmin.values[b.state("s0")] == 0.0


def test_t3_mec_decomposition():
    b, m = mdp({"s0": [("a", {"s1": 1}), ("b", {"g": .5, "x": .5})],
                "s1": [("c", {"s0": 1}), ("d", {"g": .9, "x": .1})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    maybe = mask(b, m, "s0", "s1")
    label, internal = graph.maximal_end_components(m, maybe)
    assert label[b.state("s0")] == label[b.state("s1")] >= 0
    assert internal.tolist() == [True, False, True, False, False, False]


# ------------------------------------------------------------------------------ T4-T6
@pytest.mark.parametrize("method", CYCLIC)
def test_t4_zero_reward_end_component_for_rmin(method):
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"g": 1})], "g": [("g", {"g": 1})]},
               rewards={("s0", "b"): 1.0})
    g = mask(b, m, "g")
    rew = m.rewards[""].per_row(m.row_state)
    rmin = reachability_rewards(m, rew, g, opt="min", env=env(method), scheduler=True)
    assert rmin.values[0] == pytest.approx(1.0, rel=1e-6)
    assert rmin.scheduler.choices[0] == 1
    rmax = reachability_rewards(m, rew, g, opt="max", env=env(method))
    assert rmax.values[0] == np.inf


@pytest.mark.parametrize("method", CYCLIC)
def test_t5_positive_reward_end_component(method):
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"g": 1})], "g": [("g", {"g": 1})]},
               rewards={("s0", "a"): 1.0, ("s0", "b"): 3.0})
    rew = m.rewards[""].per_row(m.row_state)
    g = mask(b, m, "g")
    assert reachability_rewards(m, rew, g, opt="min", env=env(method)).values[0] == \
        pytest.approx(3.0, rel=1e-6)
    assert reachability_rewards(m, rew, g, opt="max", env=env(method)).values[0] == np.inf


@pytest.mark.parametrize("method", CYCLIC)
def test_t6_reward_bounds(method):
    b, m = mdp({"s0": [("a", {"g": 1}), ("b", {"s0": .5, "g": .5})], "g": [("g", {"g": 1})]},
               rewards={("s0", "a"): 2.0, ("s0", "b"): 3.0})
    rew = m.rewards[""].per_row(m.row_state)
    g = mask(b, m, "g")
    rmax = reachability_rewards(m, rew, g, opt="max", env=env(method), scheduler=True)
    rmin = reachability_rewards(m, rew, g, opt="min", env=env(method), scheduler=True)
    assert rmax.values[0] == pytest.approx(6.0, rel=1e-6)
    assert rmin.values[0] == pytest.approx(2.0, rel=1e-6)
    assert rmax.scheduler.choices[0] == 1 and rmin.scheduler.choices[0] == 0
    if method not in ESTIMATES:
        assert rmax.lower[0] <= 6.0 <= rmax.upper[0]


# ------------------------------------------------------------------------------ T7-T9
@pytest.mark.parametrize("method", DTMC_ALL)
def test_t7_infinite_reward(method):
    P = sp.csr_matrix(np.array([[0, .5, .5], [0, 1, 0], [0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.array([1., 0, 0]))})
    g = np.array([0, 1, 0], bool)
    assert reachability_probabilities(m, g, env=env(method)).values[0] == 0.5
    assert reachability_rewards(m, m.rewards["r"].per_row(m.row_state), g,
                                env=env(method)).values[0] == np.inf


def test_t8_reward_timing():
    P = sp.csr_matrix(np.array([[0, 1.], [0, 1.]]))
    m = Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.array([1., 5.]))})
    rew = m.rewards["r"].per_row(m.row_state)
    t = np.array([False, True])
    assert reachability_rewards(m, rew, t).values.tolist() == [1.0, 0.0]
    assert cumulative_rewards(m, rew, 1).values[0] == 1
    assert cumulative_rewards(m, rew, 2).values[0] == 6
    assert instantaneous_rewards(m, m.rewards["r"].state, 0).values[0] == 1
    assert instantaneous_rewards(m, m.rewards["r"].state, 1).values[0] == 5
    assert total_rewards(m, rew).values[0] == np.inf


def test_t9_transition_rewards_reduce_to_expectations():
    # s0 -> s1 (1/2, reward 4), s0 -> s2 (1/2, reward 0): expected action reward 2
    P = sp.csr_matrix(np.array([[0, .5, .5], [0, 1, 0], [0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0], rewards={"t": RewardModel(action=np.array([2., 0, 0]))})
    t = np.array([0, 1, 1], bool)
    assert reachability_rewards(m, m.rewards["t"].per_row(m.row_state), t).values[0] == 2.0


# ------------------------------------------------------------------------------ T10
def haddad_monmege(N, p=0.7, q=0.5):
    src, dst, pr = [], [], []
    for x in range(2 * N + 1):
        if x == N:
            src += [x, x]; dst += [N - 1, N + 1]; pr += [p, 1 - p]
        elif 0 < x < N:
            src += [x, x]; dst += [x - 1, N]; pr += [q, 1 - q]
        elif N < x < 2 * N:
            src += [x, x]; dst += [x + 1, N]; pr += [q, 1 - q]
        else:
            src += [x]; dst += [x]; pr += [1.0]
    return Dtmc.from_arrays(2 * N + 1, src, dst, pr, initial_states=[N])


@pytest.mark.parametrize("N", [10, 20, 40, 100, 300])
def test_t10_haddad_monmege_defaults_are_right(N):
    m = haddad_monmege(N)
    target = np.zeros(m.n_states, bool)
    target[0] = True
    r = reachability_probabilities(m, target)
    assert abs(r.values[N] - 0.7) <= 1e-6
    assert r.accuracy in ("exact", "bounded")
    assert r.lower[N] <= 0.7 <= r.upper[N]
    done = target.copy()
    done[2 * N] = True
    steps = reachability_rewards(m, np.ones(m.n_choices), done).values[N]
    assert steps == pytest.approx(3 * 2 ** (N - 1) - 2, rel=1e-6)


def test_t10_naive_value_iteration_is_far_off_and_tagged_estimated():
    m = haddad_monmege(20)
    target = np.zeros(m.n_states, bool)
    target[0] = True
    r = reachability_probabilities(m, target, env=SolverEnv(method="value"))
    assert r.accuracy == "estimated"
    assert abs(r.values[20] - 0.7) > 0.1


def test_t10_linear_certificate_rejects_ill_conditioned_solve():
    from mcadas.engine.solvers import linear_solve
    from mcadas.engine.system import make_system
    m = haddad_monmege(40)
    target = np.zeros(m.n_states, bool)
    target[0] = True
    no = graph.prob0(m, np.ones(m.n_states, bool), target)
    maybe = ~(no | target)
    x, err = linear_solve(make_system(m, maybe, target.astype(float)), SolverEnv())
    assert err is None or err.max() > 1e-6


def test_iteration_limit_raises_with_residual():
    m = haddad_monmege(12)
    target = np.zeros(m.n_states, bool)
    target[0] = True
    with pytest.raises(NotConvergedError) as e:
        reachability_probabilities(m, target, env=SolverEnv(method="interval",
                                                             max_iterations=50))
    assert e.value.iterations == 50 and e.value.residual > 0


# ------------------------------------------------------------------------------ T11-T13
def test_t11_qualitative_sets():
    b, m = mdp({"s0": [("a", {"g": 1}), ("b", {"s0": 1})], "s1": [("c", {"s1": .5, "g": .5})],
                "g": [("g", {"g": 1})]})
    g = mask(b, m, "g")
    t = np.ones(m.n_states, bool)
    s0, s1 = b.state("s0"), b.state("s1")
    assert graph.prob1e(m, t, g)[s0] and not graph.prob1a(m, t, g)[s0]
    assert graph.prob0e(m, t, g)[s0]
    assert graph.prob1a(m, t, g)[s1]
    for opt, v0 in (("max", 1.0), ("min", 0.0)):
        r = reachability_probabilities(m, g, opt=opt)
        assert r.values[s0] == v0 and r.values[s1] == 1.0


def test_t12_mec_needs_second_round():
    b, m = mdp({0: [("a", {1: .5, 2: .5})], 1: [("b", {0: 1}), ("b2", {1: 1})],
                2: [("c", {3: 1})], 3: [("d", {2: 1})]}, init=0)
    label, internal = graph.maximal_end_components(m, np.ones(4, bool))
    assert label[0] == -1
    assert label[1] >= 0 and label[2] == label[3] >= 0 and label[1] != label[2]
    assert internal.tolist() == [False, False, True, True, True]


def test_t13_step_dependent_scheduler():
    b, m = mdp({"s0": [("a", {"g": .5, "x": .5}), ("b", {"s1": 1})], "s1": [("c", {"g": 1})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    g = mask(b, m, "g")
    t = np.ones(m.n_states, bool)
    s0 = b.state("s0")
    assert bounded_until_probabilities(m, t, g, 1, opt="max").values[s0] == 0.5
    r2 = bounded_until_probabilities(m, t, g, 2, opt="max", scheduler=True)
    assert r2.values[s0] == 1.0
    assert bounded_until_probabilities(m, t, g, 2, opt="min").values[s0] == 0.5
    sch = r2.scheduler
    assert sch.choice(s0, 0) == 1          # 2 steps left: b
    r1 = bounded_until_probabilities(m, t, g, 1, opt="max", scheduler=True)
    assert r1.scheduler.choice(s0, 0) == 0  # 1 step left: a
    # replay the step-dependent scheduler by unfolding: value must be 1
    x = g.astype(float)
    decisions = list(sch.decisions())
    for step in reversed(range(2)):
        rows = m.group_starts[:-1] + decisions[step]
        x = np.where(g, 1.0, m.transitions[rows] @ x)
    assert x[s0] == 1.0


# ------------------------------------------------------------------------------ T14-T17
def test_t14_bounded_and_next():
    m = Dtmc(sp.csr_matrix(np.array([[.5, .5], [0, 1.]])), initial_states=[0])
    g = np.array([False, True])
    t = np.ones(2, bool)
    assert bounded_until_probabilities(m, t, g, 3).values[0] == 0.875
    assert next_probabilities(m, g).values[0] == 0.5
    # G<=3 !g = 1 - F<=3 g
    assert 1 - bounded_until_probabilities(m, t, g, 3).values[0] == 0.125


def test_bounded_interval_until():
    # s0 -> s1 -> g chain: F[2,2] g holds, F[0,1] g does not
    m = Dtmc(sp.csr_matrix(np.array([[0, 1., 0], [0, 0, 1.], [0, 0, 1.]])),
             initial_states=[0])
    g = np.array([False, False, True])
    t = np.ones(3, bool)
    assert bounded_until_probabilities(m, t, g, 0, lower_steps=2).values[0] == 1.0
    assert bounded_until_probabilities(m, t, g, 1, lower_steps=0).values[0] == 0.0
    assert bounded_until_probabilities(m, t, g, None, lower_steps=3).values[0] == 1.0


@pytest.mark.parametrize("method", ["policy", "interval", "auto", "topological", "value"])
def test_t15_policy_iteration_needs_proper_policy(method):
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"g": .5, "x": .5})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    r = reachability_probabilities(m, mask(b, m, "g"), opt="max", env=env(method))
    assert r.values[0] == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize("method", ALL)
def test_t16_acyclic_solver(method):
    b, m = mdp({0: [("a", {1: .5, 2: .5}), ("b", {2: 1})], 1: [("c", {"g": .6, "x": .4})],
                2: [("d", {"g": .9, "x": .1}), ("e", {1: 1})], "g": [("g", {"g": 1})],
                "x": [("x", {"x": 1})]}, init=0)
    g = mask(b, m, "g")
    rmax = reachability_probabilities(m, g, opt="max", env=env(method), scheduler=True)
    rmin = reachability_probabilities(m, g, opt="min", env=env(method), scheduler=True)
    assert close(rmax.values[:3], [0.9, 0.6, 0.9])
    assert close(rmin.values[:3], [0.6, 0.6, 0.6])
    check_scheduler(m, rmax, g, 0.9)
    check_scheduler(m, rmin, g, 0.6)
    if method in ("auto", "acyclic"):
        assert rmax.accuracy == "exact" and rmax.method == "acyclic"


@pytest.mark.parametrize("method", DTMC_ALL)
def test_t17_self_loop_divided_out(method):
    m = Dtmc(sp.csr_matrix(np.array([[.5, .25, .25], [0, 1, 0], [0, 0, 1.]])),
             initial_states=[0])
    r = reachability_probabilities(m, np.array([False, True, False]), env=env(method))
    assert r.values[0] == pytest.approx(0.5, abs=1e-6)
    if method in ("auto", "acyclic"):
        assert r.values[0] == 0.5 and r.accuracy == "exact"


# ------------------------------------------------------------------------------ T18-T20
def test_t18_total_vs_reachability_reward():
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"s1": 1})], "s1": [("s", {"s1": 1})]},
               rewards={("s0", "b"): 3.0})
    rew = m.rewards[""].per_row(m.row_state)
    s1 = mask(b, m, "s1")
    assert reachability_rewards(m, rew, s1, opt="max").values[0] == np.inf
    assert total_rewards(m, rew, opt="min").values[0] == 0.0


def test_t19_positive_end_component_in_total():
    b, m = mdp({"s0": [("a", {"s0": 1}), ("b", {"s1": 1})], "s1": [("s", {"s1": 1})]},
               rewards={("s0", "a"): 1.0, ("s0", "b"): 5.0})
    rew = m.rewards[""].per_row(m.row_state)
    assert total_rewards(m, rew, opt="max").values[0] == np.inf
    assert total_rewards(m, rew, opt="min").values[0] == pytest.approx(5.0, rel=1e-6)


def test_t20_bscc_reward():
    P = sp.csr_matrix(np.array([[0, .5, .5], [0, 1, 0], [0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0])
    assert total_rewards(m, np.array([0., 0, 1])).values[0] == np.inf
    assert total_rewards(m, np.array([2., 0, 0])).values[0] == 2.0


def test_steady_state_and_long_run_reward():
    # s0 -> BSCC {s1,s2} (1/2) that alternates, or -> s3 absorbing (1/2)
    P = sp.csr_matrix(np.array([[0, .5, 0, .5], [0, 0, 1, 0], [0, .5, .5, 0], [0, 0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0])
    # stationary on {1,2}: pi1 = 1/3, pi2 = 2/3
    r = steady_state_probabilities(m, np.array([0, 0, 1, 0], bool))
    assert r.values[0] == pytest.approx(Fraction(1, 3), abs=1e-12)
    lr = long_run_rewards(m, np.array([0, 3., 0, 1.]))
    assert lr.values[0] == pytest.approx(0.5 * 1 + 0.5 * 1, abs=1e-12)


# ------------------------------------------------------------------------------ T25-T27
def test_t25_deadlock_fixed_with_self_loop():
    m = Dtmc(sp.csr_matrix(np.array([[0, 1., 0], [0, 0, 0], [0, 0, 1.]])), initial_states=[0],
             fix_deadlocks=True)
    g = np.array([False, False, True])
    assert reachability_probabilities(m, g).values[0] == 0.0
    assert reachability_rewards(m, np.ones(3), g).values[0] == np.inf


def test_t26_nested_prob1e():
    b, m = mdp({"s0": [("a", {"s1": .5, "x": .5})], "s1": [("c", {"g": 1})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]})
    g = mask(b, m, "g")
    p1e = graph.prob1e(m, np.ones(m.n_states, bool), g)
    assert not p1e[b.state("s0")] and p1e[b.state("s1")] and p1e[b.state("g")]
    assert reachability_probabilities(m, g, opt="max").values[b.state("s0")] == 0.5


def test_prob1e_through_the_end_component_quotient_by_hand():
    """Pmax = 1 states from one end-component collapse and one counting BFS.  By hand:
    {s0, s1} is an end component whose best exit is s1's b (0.9 to g, 0.1 to the trap x),
    so Pmax = 0.9 there; s4 <-> s5 reaches g almost surely; s6 picks b into s4; s7 retries
    its b loop until g.  The textbook nested fixpoint agrees."""
    from mcadas.engine.probabilities import prob1e_quotient
    b, m = mdp({"s0": [("a", {"s1": 1}), ("b", {"g": .5, "x": .5})],
                "s1": [("a", {"s0": 1}), ("b", {"g": .9, "x": .1})],
                "x": [("x", {"x": 1})], "g": [("g", {"g": 1})],
                "s4": [("a", {"s5": 1})], "s5": [("a", {"s4": .5, "g": .5})],
                "s6": [("a", {"s0": .5, "x": .5}), ("b", {"s4": 1})],
                "s7": [("a", {"s7": .5, "x": .5}), ("b", {"s7": .5, "g": .5})]})
    g = mask(b, m, "g")
    true = np.ones(m.n_states, bool)
    want = mask(b, m, "g", "s4", "s5", "s6", "s7")
    assert np.array_equal(prob1e_quotient(m, true, g), want)
    assert np.array_equal(graph.prob1e(m, true, g), want)
    r = reachability_probabilities(m, g, opt="max")
    assert r.values[b.state("s0")] == pytest.approx(0.9, abs=1e-12)
    assert r.values[b.state("s1")] == pytest.approx(0.9, abs=1e-12)
    assert (r.values[want] == 1.0).all() and r.values[b.state("x")] == 0.0


def test_prob1e_quotient_agrees_with_the_nested_fixpoint_on_random_mdps():
    from mcadas.engine.probabilities import prob1e_quotient
    rng = np.random.default_rng(7)
    for _ in range(400):
        n = int(rng.integers(1, 10))
        b = ModelBuilder("mdp")
        for s in range(n):
            b.state(s)
        for s in range(n):
            for _c in range(int(rng.integers(1, 4))):
                succ = rng.choice(n, size=min(int(rng.integers(1, 4)), n), replace=False)
                p = rng.random(succ.size) + 0.1
                b.add_choice(s, {int(t): float(q) for t, q in zip(succ, p / p.sum())})
        m = b.build()
        psi, phi = rng.random(n) < 0.25, rng.random(n) < 0.8
        assert np.array_equal(prob1e_quotient(m, phi, psi), graph.prob1e(m, phi, psi))


def test_t27_stored_zero_is_not_an_edge():
    P = sp.csr_matrix((np.array([1.0, 0.0, 1.0, 1.0]), np.array([0, 1, 1, 2]),
                       np.array([0, 2, 3, 4])), shape=(3, 3))
    m = Dtmc(P, initial_states=[0])
    assert m.n_transitions == 3
    assert reachability_probabilities(m, np.array([False, True, False])).values[0] == 0.0


def test_mdp_without_opt_is_refused():
    b, m = mdp({"s0": [("a", {"s0": 1})]})
    with pytest.raises(UnsupportedError, match="min or max"):
        reachability_probabilities(m, np.array([True]))


def test_acyclic_method_refuses_cycles():
    m = haddad_monmege(3)
    t = np.zeros(m.n_states, bool)
    t[0] = True
    with pytest.raises(UnsupportedError, match="self-loops"):
        reachability_probabilities(m, t, env=SolverEnv(method="acyclic"))


def test_t6_baier_bound_is_tight():
    from mcadas.engine.solvers import baier_upper_bound
    from mcadas.engine.system import make_system
    b, m = mdp({"s0": [("a", {"g": 1}), ("b", {"s0": .5, "g": .5})], "g": [("g", {"g": 1})]},
               rewards={("s0", "a"): 2.0, ("s0", "b"): 3.0})
    rew = m.rewards[""].per_row(m.row_state)
    system = make_system(m, ~mask(b, m, "g"), np.zeros(2), rew)
    assert baier_upper_bound(system) == pytest.approx(6.0, rel=1e-8)
    assert baier_upper_bound(system) >= 6.0


def test_gauss_seidel_dtmc_is_a_triangular_sweep_and_estimated():
    m = haddad_monmege(6)
    t = np.zeros(m.n_states, bool)
    t[0] = True
    r = reachability_probabilities(m, t, env=SolverEnv(method="gauss-seidel"))
    assert r.accuracy == "estimated" and r.method == "gauss-seidel"
    jac = reachability_probabilities(m, t, env=SolverEnv(method="value"))
    assert r.iterations < jac.iterations        # Gauss-Seidel needs fewer sweeps
    assert abs(r.values[6] - 0.7) < 1e-3


@pytest.mark.parametrize("method", CYCLIC)
def test_rmax_total_with_zero_reward_end_component(method):
    # s0 <-> s1 zero-reward cycle; exits: s0 -(1)-> {g,x}/2, s1 -(5)-> g.  Rmax[C] = 5 by
    # looping to s1 and leaving there (the stay-forever option is worth 0 and loses).
    b, m = mdp({0: [("to1", {1: 1}), ("out", {"g": .5, "x": .5})],
                1: [("to0", {0: 1}), ("exit", {"g": 1})],
                "g": [("g", {"g": 1})], "x": [("x", {"x": 1})]}, init=0,
               rewards={(0, "out"): 1.0, (1, "exit"): 5.0})
    rew = m.rewards[""].per_row(m.row_state)
    r = total_rewards(m, rew, opt="max", env=env(method), scheduler=True)
    assert r.values[0] == pytest.approx(5.0, rel=1e-6)
    assert r.values[1] == pytest.approx(5.0, rel=1e-6)
    d = m.induced_dtmc(r.scheduler)
    rows = m.group_starts[:-1] + r.scheduler.choices
    again = total_rewards(d, rew[rows])
    assert again.values[0] == pytest.approx(5.0, rel=1e-6)


def test_rmax_total_infinite_scheduler_visits_the_positive_row():
    # MEC {0, 1}: 0 has a zero-reward self-loop and a move to 1; 1 has a positive row back
    b, m = mdp({0: [("stay", {0: 1}), ("go", {1: 1})], 1: [("back", {0: 1})]}, init=0,
               rewards={(1, "back"): 2.0})
    rew = m.rewards[""].per_row(m.row_state)
    r = total_rewards(m, rew, opt="max", scheduler=True)
    assert np.isinf(r.values).all()
    rows = m.group_starts[:-1] + r.scheduler.choices
    assert np.isinf(total_rewards(m.induced_dtmc(r.scheduler), rew[rows]).values[0])


def test_doctests_of_the_engine_modules():
    import doctest
    import importlib

    names = ["mcadas.engine", "mcadas.engine.result", "mcadas.engine.probabilities",
             "mcadas.api"]
    for name in names:
        mod = importlib.import_module(name)
        result = doctest.testmod(mod, verbose=False)
        assert result.attempted > 0, name
        assert result.failed == 0, name


@pytest.mark.parametrize("n, cyclic", [(300, False), (240, True), (300, True),
                                      (20_050, True)])
def test_sparse_linear_solve_in_each_ordering_keeps_its_certificate(n, cyclic):
    """The certified sparse solve: an acyclic chain (one back substitution in topological
    order), a chain with one strongly connected component below and above the size from
    which the component is ordered by reverse Cuthill-McKee (``RCM_SCC_MIN``: SuperLU in
    the state order / in RCM order), and a large one.
    Closed forms: the acyclic chain (i -> i+1 or goal, 1/2 each; the last state -> goal or
    fail) reaches the goal with 1 - 2^-(n-i); gambler's ruin with p = 0.6 up, 0.4 down
    reaches n from i with (1 - (2/3)^i) / (1 - (2/3)^n)."""
    goal, fail = n, n + 1
    rows, cols, vals = [], [], []
    for i in range(n):
        if cyclic:
            up, down = (i + 1 if i + 1 < n else goal), (i - 1 if i > 0 else fail)
            rows += [i, i]
            cols += [up, down]
            vals += [0.6, 0.4]
        else:
            rows += [i, i]
            cols += [i + 1 if i + 1 < n else fail, goal]
            vals += [0.5, 0.5]
    rows += [goal, fail]
    cols += [goal, fail]
    vals += [1.0, 1.0]
    m = Dtmc(sp.csr_matrix((vals, (rows, cols)), shape=(n + 2, n + 2)), initial_states=[0])
    target = np.zeros(n + 2, bool)
    target[goal] = True
    r = reachability_probabilities(m, target, env=SolverEnv(method="linear"))
    i = np.arange(n, dtype=float)
    if cyclic:
        # states are 0..n-1 for walker positions 1..n (position 0 = fail)
        want = (1 - (2 / 3) ** (i + 1)) / (1 - (2 / 3) ** (n + 1))
    else:
        want = 1 - 0.5 ** (n - i)
    assert str(r.accuracy) == "bounded" and r.method == "linear"
    assert (r.lower[:n] <= want * (1 + 1e-12)).all() and (want * (1 - 1e-12) <= r.upper[:n]).all()
    np.testing.assert_allclose(r.values[:n], want, rtol=1e-10)


def _two_walks(n, choices):
    """Two random walks in sequence: walk A on positions 0..n (0 fails, n enters walk B at
    position 1), walk B on 0..n (0 fails, n is the goal).  ``choices`` are the (up, stay,
    down) distributions every interior position offers.  State ids: A's positions 1..n-1,
    then B's 1..n-1, then fail, goal; 2n states in all, two strongly connected blocks."""
    from mcadas.models import Mdp
    k = n - 1
    fail, goal = 2 * k, 2 * k + 1
    rows, cols, vals = [], [], []
    r = 0
    gs = [0]
    for s in range(2 * k):
        pos, base = (s + 1, 0) if s < k else (s - k + 1, k)
        up = base + pos if pos + 1 < n else (k if base == 0 else goal)   # A's top -> B's 1
        down = base + pos - 2 if pos > 1 else fail
        for pu, ps, pd in choices:
            for c, p in ((up, pu), (s, ps), (down, pd)):
                if p:
                    rows.append(r)
                    cols.append(c)
                    vals.append(p)
            r += 1
        gs.append(r)
    for s in (fail, goal):
        rows.append(r)
        cols.append(s)
        vals.append(1.0)
        r += 1
        gs.append(r)
    P = sp.csr_matrix((vals, (rows, cols)), shape=(r, 2 * k + 2))
    target = np.zeros(2 * k + 2, bool)
    target[goal] = True
    return Mdp(P, group_starts=gs, initial_states=[0]), target


@pytest.mark.parametrize("method", ["policy", "auto"])
def test_policy_iteration_sparse_evaluation_on_two_walks(method):
    """Policy iteration on an MDP above the dense-solve size (the sparse policy
    evaluation: SuperLU in the chain's SCC order, two cyclic blocks).  Closed forms of
    gambler's ruin on 0..n from position i: up 0.6 / down 0.4 reaches n with
    (1 - (2/3)^i) / (1 - (2/3)^n) (the maximum), the fair walk with i/n (the minimum);
    through both walks the value is A's times B's from position 1.  Expected steps to
    absorption: the fair walk i (n - i), the lazy one (stay 1/2, up and down 1/4 each)
    2 i (n - i), the minimum and the maximum over the two."""
    n = 300
    model, target = _two_walks(n, [(0.6, 0, 0.4), (0.5, 0, 0.5)])
    i = np.arange(1, n, dtype=float)
    bold = (1 - (2 / 3) ** i) / (1 - (2 / 3) ** n)
    fair = i / n
    env = SolverEnv(method=method)
    for opt, f in (("max", bold), ("min", fair)):
        r = reachability_probabilities(model, target, opt=opt, env=env)
        want = np.concatenate([f * f[0], f])
        assert str(r.accuracy) == "bounded"
        assert (r.lower[:2 * (n - 1)] <= want * (1 + 1e-12)).all()
        assert (want * (1 - 1e-12) <= r.upper[:2 * (n - 1)]).all()
        np.testing.assert_allclose(r.values[:2 * (n - 1)], want, rtol=1e-9)
    model, target = _two_walks(n, [(0.5, 0, 0.5), (0.25, 0.5, 0.25)])
    # steps until absorption (fail or goal): c i (n - i) in each walk (c = 1 fair, the
    # minimum; c = 2 lazy, the maximum: the same exits, twice the time); from walk A
    # position i, plus the probability i/n of entering B at its position 1 times B's
    # c (n - 1)
    absorb = target.copy()
    absorb[-2] = True
    steps = np.ones(model.n_choices)
    for opt, c in (("min", 1.0), ("max", 2.0)):
        want_b = c * i * (n - i)
        want = np.concatenate([want_b + i / n * c * (n - 1), want_b])
        r = reachability_rewards(model, steps, absorb, opt=opt, env=env)
        assert str(r.accuracy) == "bounded"
        np.testing.assert_allclose(r.values[:2 * (n - 1)], want, rtol=1e-9)
        assert (r.lower[:2 * (n - 1)] <= want * (1 + 1e-12)).all()
        assert (want * (1 - 1e-12) <= r.upper[:2 * (n - 1)]).all()

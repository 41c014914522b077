"""Interval models and robust verification: validation, hand-computed values, exhaustive
resolution over the vertices of the interval polytopes (checked with the independent nominal
engine on the vertex MDP), and a property test that every DTMC sampled inside the intervals
has its value inside the robust bounds."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import mcadas
from mcadas.engine import (SolverEnv, reachability_probabilities, reachability_rewards,
                           bounded_until_probabilities)
from mcadas.engine import robust as R
from mcadas.errors import ModelError, UnsupportedError
from mcadas.models import Dtmc, IntervalDtmc, IntervalMdp, Mdp, Valuations

ENV = SolverEnv(precision=1e-10)


# ----------------------------------------------------------------------------- helpers
def vertices(lo, up):
    """All vertices of {lo <= p <= up, sum p = 1} (at most one coordinate strictly inside)."""
    d = len(lo)
    out = set()
    for j in range(d):
        others = [i for i in range(d) if i != j]
        for bits in itertools.product((0, 1), repeat=d - 1):
            p = np.empty(d)
            for i, bit in zip(others, bits):
                p[i] = up[i] if bit else lo[i]
            p[j] = 1.0 - p[others].sum()
            if lo[j] - 1e-12 <= p[j] <= up[j] + 1e-12:
                out.add(tuple(np.round(p, 12)))
    return [np.array(v) for v in out]


def vertex_mdp(model, rows=None):
    """The MDP whose choices at a state are (row, vertex of that row's polytope) pairs:
    nature-only resolution as an ordinary MDP (for the nominal engine)."""
    L, U = model.lower, model.upper
    rows = np.arange(model.n_choices) if rows is None else rows
    rs, r_i, c_i, p_i = [], [], [], []
    k = 0
    for r in rows:
        a, b = L.indptr[r], L.indptr[r + 1]
        cols = L.indices[a:b]
        for v in vertices(L.data[a:b], U.data[a:b]):
            rs.append(model.row_state[r])
            r_i.extend([k] * len(cols))
            c_i.extend(cols)
            p_i.extend(v)
            k += 1
    order = np.argsort(rs, kind="stable")
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    return Mdp.from_arrays(model.n_states, np.array(rs)[order], inv[np.array(r_i)], c_i, p_i,
                           initial_states=model.initial_states)


def random_interval_model(rng, n, mdp=False, zero_lower=0.3):
    """States n-1 (the target in the tests) and n-2 absorb; the others have 1-2 rows (MDP)
    with 1-3 successors each and random intervals around a random distribution."""
    rows_state, r_i, c_i, lo_i, up_i = [], [], [], [], []
    k = 0
    for s in range(n):
        if s >= n - 2 and n > 2:
            rows_state.append(s)
            r_i.append(k)
            c_i.append(s)
            lo_i.append(1.0)
            up_i.append(1.0)
            k += 1
            continue
        for _ in range(rng.integers(1, 3) if mdp else 1):
            d = min(int(rng.integers(2, 4)), n)
            succ = rng.choice(n, size=d, replace=False)
            p = rng.dirichlet(np.ones(d))
            lo = np.where(rng.random(d) < zero_lower, 0.0, p * rng.uniform(0.3, 1, d))
            up = np.minimum(1.0, p + (1 - p) * rng.uniform(0, 0.5, d))
            rows_state.append(s)
            r_i.extend([k] * d)
            c_i.extend(succ)
            lo_i.extend(lo)
            up_i.extend(up)
            k += 1
    if mdp:
        return IntervalMdp.from_arrays(n, rows_state, r_i, c_i, lo_i, up_i, initial_states=[0])
    return IntervalDtmc.from_arrays(n, r_i, c_i, lo_i, up_i, initial_states=[0])


def sample_inside(model, rng):
    """A random distribution inside every row's intervals (a random convex combination of
    two vertices)."""
    L, U = model.lower, model.upper
    data = np.empty(L.nnz)
    for r in range(model.n_choices):
        a, b = L.indptr[r], L.indptr[r + 1]
        vs = vertices(L.data[a:b], U.data[a:b])
        i, j = rng.integers(len(vs)), rng.integers(len(vs))
        t = rng.random()
        data[a:b] = t * vs[i] + (1 - t) * vs[j]
    P = sp.csr_matrix((data, L.indices, L.indptr), shape=L.shape)
    if model.is_mdp:
        return Mdp(P, group_starts=model.group_starts, initial_states=model.initial_states)
    return Dtmc(P, initial_states=model.initial_states)


def robust(model, target, ctrl, nature, env=ENV):
    return R.robust_reachability_probabilities(model, target, ctrl=ctrl, nature=nature,
                                               env=env)


def exhaustive(model, target, ctrl, nature):
    """opt_ctrl opt_nature P(F target) by enumeration: memoryless deterministic controller
    schedulers (enough for turn-based stochastic reachability games) times nature's vertex
    MDP solved by the nominal engine."""
    if not model.is_mdp or ctrl == nature:
        m = vertex_mdp(model)
        return reachability_probabilities(m, target, opt=nature, env=ENV).values
    gs = model.group_starts
    counts = np.diff(gs)
    best = None
    for choice in itertools.product(*[range(c) for c in counts]):
        rows = gs[:-1] + np.array(choice)
        m = vertex_mdp(model, rows)
        v = reachability_probabilities(m, target, opt=nature, env=ENV).values
        if best is None:
            best = v
        else:
            best = np.maximum(best, v) if ctrl == "max" else np.minimum(best, v)
    return best


# ----------------------------------------------------------------------------- data layer
def test_rows_must_admit_a_distribution_and_the_error_names_the_row():
    with pytest.raises(ModelError, match=r"state 1 admit no probability distribution: its "
                                         r"lower bounds sum to 1\.1"):
        IntervalDtmc.from_arrays(2, [0, 1, 1], [1, 0, 1], [1, 0.5, 0.6], [1, 0.6, 0.7],
                                 initial_states=[0])
    with pytest.raises(ModelError, match=r"choice 1 of state 0 \(row 1\).*upper bounds sum "
                                         r"to 0\.9"):
        # state 0: choice 0 -> 1 surely; choice 1 -> 0 in [0.1, 0.4], -> 1 in [0.2, 0.5]
        IntervalMdp.from_arrays(2, [0, 0, 1], [0, 1, 1, 2], [1, 0, 1, 1], [1, 0.1, 0.2, 1],
                                [1, 0.4, 0.5, 1], initial_states=[0])
    with pytest.raises(ModelError, match=r"state 0 has the interval \[0\.5, 0\.4\]"):
        IntervalDtmc.from_arrays(2, [0, 0, 1], [0, 1, 1], [0.5, 0.5, 1], [0.4, 0.6, 1],
                                 initial_states=[0])


def test_lower_bound_zero_edges_and_tightening():
    # 0 -> 1 in [0, 0.5], 0 -> 2 in [0.2, 1]: the edge to 1 can be removed, the one to 2
    # carries at least 0.5 because 1 can take at most 0.5
    m = IntervalDtmc.from_arrays(3, [0, 0, 1, 2], [1, 2, 1, 2], [0, 0.2, 1, 1],
                                 [0.5, 1, 1, 1], initial_states=[0])
    lo, up = m.tight_bounds
    assert lo[:2].tolist() == [0.0, 0.5] and up[:2].tolist() == [0.5, 1.0]
    assert m.n_transitions == 4 and not m.is_point
    assert m.contains(m.nominal())
    # an edge whose upper bound is 0 is no edge
    m0 = IntervalDtmc.from_arrays(2, [0, 0, 1], [0, 1, 1], [1, 0, 1], [1, 0, 1],
                                  initial_states=[0])
    assert m0.n_transitions == 2


def test_deadlocks_and_point_models():
    m = IntervalDtmc.from_arrays(3, [0, 0], [1, 2], [0.5, 0.5], [0.5, 0.5], initial_states=[0],
                                 fix_deadlocks=True)
    assert m.n_fixed_deadlocks == 2 and m.lower[1, 1] == 1 and m.upper[2, 2] == 1
    with pytest.raises(ModelError, match="state 1 has no outgoing transition"):
        IntervalDtmc.from_arrays(3, [0, 0], [1, 2], [0.5, 0.5], [0.5, 0.5], initial_states=[0])
    die = mcadas.load_model(mcadas.example_path("die"))
    point = IntervalDtmc.from_point(die)
    assert point.is_point
    six = die.labels["six"]
    a = reachability_probabilities(die, six).values
    for nat in ("min", "max"):
        np.testing.assert_allclose(robust(point, six, None, nat).values, a, atol=1e-12)


# ----------------------------------------------------------------------------- by hand
def prism_test_model():
    """PRISM's prism-tests/functionality/verify/idtmcs/test.prism."""
    val = Valuations(("s",), {"s": np.arange(4)})
    return IntervalDtmc.from_arrays(4, [0, 0, 1, 2, 3], [1, 2, 1, 2, 3], [0.1, 0.8, 1, 1, 1],
                                    [0.2, 0.9, 1, 1, 1], initial_states=[0], valuations=val)


@pytest.mark.parametrize("prop,expected", [
    ("Pmin=? [ F s=1 ]", 0.1), ("Pmax=? [ F s=1 ]", 0.2), ("Pmin=? [ F s=2 ]", 0.8),
    ("Pmax=? [ F s=2 ]", 0.9), ("Pmin=? [ (G! s=1) ]", 0.8), ("Pmax=? [ (G! s=1) ]", 0.9),
    ("Pmin=? [ (G! s=2) ]", 0.1), ("Pmax=? [ (G! s=2) ]", 0.2),
    ("Pmin=? [ X s=1 ]", 0.1), ("Pmax=? [ F<=1 s=2 ]", 0.9), ("P>=0.1 [ F s=1 ]", True),
    ("P>=0.15 [ F s=1 ]", False), ("P<=0.2 [ F s=1 ]", True)])
def test_prism_idtmc_test_model(prop, expected):
    r = mcadas.check(prism_test_model(), prop)
    if isinstance(expected, bool):
        assert r.value is expected
    else:
        assert r.value == pytest.approx(expected, abs=1e-12)


def test_query_forms_are_checked_against_the_model_kind():
    m = prism_test_model()
    with pytest.raises(UnsupportedError, match="needs Pmin=\\? or Pmax=\\?"):
        mcadas.check(m, "P=? [F s=1]")
    with pytest.raises(UnsupportedError, match="has no scheduler"):
        mcadas.check(m, "Pmaxmin=? [F s=1]")
    die = mcadas.load_model(mcadas.example_path("die"))
    with pytest.raises(UnsupportedError, match="is for interval MDPs"):
        mcadas.check(die, 'Pmaxmin=? [F "six"]')
    imdp = random_interval_model(np.random.default_rng(1), 4, mdp=True)
    with pytest.raises(UnsupportedError, match="Pmaxmin"):
        mcadas.check(imdp, "Pmax=? [F true]")


def test_cyclic_idtmc_by_hand():
    # 0 -> 0 in [0.2, 0.6], 0 -> 1 (goal) in [0.1, 0.5], 0 -> 2 (fail) in [0.2, 0.4]
    # value = p1 / (p1 + p2) at a vertex: min at p1=0.1, p2=0.4 -> 0.2; max 0.5/0.7 = 5/7
    m = IntervalDtmc.from_arrays(3, [0, 0, 0, 1, 2], [0, 1, 2, 1, 2],
                                 [0.2, 0.1, 0.2, 1, 1], [0.6, 0.5, 0.4, 1, 1],
                                 initial_states=[0])
    goal = np.array([False, True, False])
    lo = robust(m, goal, None, "min")
    hi = robust(m, goal, None, "max")
    assert lo.accuracy == hi.accuracy == "bounded"
    assert lo.lower[0] <= 0.2 <= lo.upper[0] and lo.upper[0] - lo.lower[0] <= 1e-9
    assert hi.lower[0] <= 5 / 7 <= hi.upper[0] and hi.upper[0] - hi.lower[0] <= 1e-9


def test_nature_can_remove_an_edge_with_lower_bound_zero():
    # 0 -> 1 (goal) in [0, 0.5], 0 -> 0 in [0.5, 1]: nature can keep the chain at 0 forever
    m = IntervalDtmc.from_arrays(2, [0, 0, 1], [1, 0, 1], [0, 0.5, 1], [0.5, 1, 1],
                                 initial_states=[0])
    goal = np.array([False, True])
    assert robust(m, goal, None, "min").values[0] == 0.0
    assert robust(m, goal, None, "max").values[0] == pytest.approx(1.0)
    assert robust(m, goal, None, "max").method == "precomputation"


@pytest.mark.parametrize("seed", range(16))
@pytest.mark.parametrize("ctrl,nature", [("max", "min"), ("max", "max"), ("min", "min"),
                                         ("min", "max")])
def test_qualitative_sets_are_the_states_of_value_0_and_1(seed, ctrl, nature):
    # robust_prob0 / robust_prob1 (layered attractors) against the values of the exhaustive
    # vertex resolution: exactly the states of value 0 and 1 (half the lower bounds are 0,
    # so nature may drop those edges)
    rng = np.random.default_rng(300 + seed)
    m = random_interval_model(rng, 6, mdp=True, zero_lower=0.5)
    target = np.zeros(6, bool)
    target[5] = True
    true = np.ones(6, bool)
    want = exhaustive(m, target, ctrl, nature)
    kw = {"ctrl_reach": ctrl == "max", "nature_reach": nature == "max"}
    no = R.robust_prob0(m, true, target, **kw)
    yes = R.robust_prob1(m, true, target, no=no, **kw)
    np.testing.assert_array_equal(no, want <= 1e-9)
    np.testing.assert_array_equal(yes, want >= 1 - 1e-9)


def test_nature_must_serve_a_set_whose_lower_bounds_are_all_zero():
    # 0 -> 1 and 0 -> 2 (both goals) in [0, 0.5] each, 0 -> 3 in [0, 0.6] (tight lower
    # bounds all 0): the upper bounds outside the goals sum to 0.6, so every resolution
    # sends at least 0.4 to the goals.  With a self-loop in place of 3, every resolution
    # reaches the goals with probability 1.
    goal = np.array([False, True, True, False])
    m = IntervalDtmc.from_arrays(4, [0, 0, 0, 1, 2, 3], [1, 2, 3, 1, 2, 3],
                                 [0, 0, 0, 1, 1, 1], [0.5, 0.5, 0.6, 1, 1, 1],
                                 initial_states=[0])
    true = np.ones(4, bool)
    no = R.robust_prob0(m, true, goal, ctrl_reach=False, nature_reach=False)
    np.testing.assert_array_equal(no, [False, False, False, True])
    assert robust(m, goal, None, "min").values[0] == pytest.approx(0.4, abs=1e-9)
    loop = IntervalDtmc.from_arrays(3, [0, 0, 0, 1, 2], [1, 2, 0, 1, 2],
                                    [0, 0, 0, 1, 1], [0.5, 0.5, 0.6, 1, 1],
                                    initial_states=[0])
    g3 = np.array([False, True, True])
    yes = R.robust_prob1(loop, np.ones(3, bool), g3, ctrl_reach=False, nature_reach=False)
    np.testing.assert_array_equal(yes, [True, True, True])


@pytest.mark.parametrize("ctrl,nature,expected", [
    ("min", "max", True), ("min", "min", False), ("max", "min", True), ("max", "max", True)])
def test_qualitative_sets_on_a_long_chain(ctrl, nature, expected):
    # states 0..k-1 in a chain to the goal k, sink k+1.  Row a: next in [0.5, 1], sink in
    # [0, 0.5]; row b: next with probability 1.  A maximising nature puts everything on
    # "next" in row a, a minimising one sends 0.5 to the sink; the avoiding controller
    # (ctrl min) picks row a.  So P = 1 everywhere on the chain unless both minimise (then
    # P = 0.5 per step: only the goal has value 1, and no chain state has value 0).  One
    # layer per state: the backward attractor needs k layers.
    k = 60
    rs, r_i, c_i, lo, up = [], [], [], [], []
    r = 0
    for s in range(k):
        rs += [s, s]
        r_i += [r, r, r + 1]
        c_i += [s + 1, k + 1, s + 1]
        lo += [0.5, 0.0, 1.0]
        up += [1.0, 0.5, 1.0]
        r += 2
    for s in (k, k + 1):
        rs.append(s)
        r_i.append(r)
        c_i.append(s)
        lo.append(1.0)
        up.append(1.0)
        r += 1
    m = IntervalMdp.from_arrays(k + 2, rs, r_i, c_i, lo, up, initial_states=[0])
    goal = np.zeros(k + 2, bool)
    goal[k] = True
    true = np.ones(k + 2, bool)
    kw = {"ctrl_reach": ctrl == "max", "nature_reach": nature == "max"}
    no = R.robust_prob0(m, true, goal, **kw)
    yes = R.robust_prob1(m, true, goal, no=no, **kw)
    assert not no[:k + 1].any() and no[k + 1]
    assert yes[k] and not yes[k + 1]
    assert (yes[:k] == expected).all()
    got = robust(m, goal, ctrl, nature)
    assert got.values[0] == pytest.approx(1.0 if expected else 0.5 ** k, abs=1e-9)


def test_rewards_by_hand():
    # expected steps to leave 0: 1/p with p = P(0 -> 1) in [0.25, 0.5]
    m = IntervalDtmc.from_arrays(2, [0, 0, 1], [0, 1, 1], [0.5, 0.25, 1], [0.75, 0.5, 1],
                                 initial_states=[0])
    goal = np.array([False, True])
    one = np.ones(2)
    lo = R.robust_reachability_rewards(m, one, goal, nature="min", env=ENV)
    hi = R.robust_reachability_rewards(m, one, goal, nature="max", env=ENV)
    assert lo.lower[0] <= 2 <= lo.upper[0] and lo.upper[0] - lo.lower[0] < 1e-8
    assert hi.lower[0] <= 4 <= hi.upper[0] and hi.upper[0] - hi.lower[0] < 1e-8
    # reward 1 per step spent in 0 over two steps: 1 + P(still in 0 after one step)
    c = R.robust_cumulative_rewards(m, np.array([1.0, 0.0]), 2, nature="max")
    assert c.values[0] == pytest.approx(1 + 0.75)
    # nature can avoid the goal forever: infinite expected reward for a maximising nature
    m2 = IntervalDtmc.from_arrays(2, [0, 0, 1], [0, 1, 1], [0.5, 0, 1], [1, 0.5, 1],
                                  initial_states=[0])
    assert np.isinf(R.robust_reachability_rewards(m2, one, goal, nature="max").values[0])
    assert R.robust_reachability_rewards(m2, one, goal, nature="min", env=ENV).values[0] == \
        pytest.approx(2.0, abs=1e-8)


# ----------------------------------------------------------------------------- exhaustive
@pytest.mark.parametrize("seed", range(12))
def test_idtmc_matches_exhaustive_vertex_resolution(seed):
    rng = np.random.default_rng(seed)
    m = random_interval_model(rng, 7)
    target = np.zeros(7, bool)
    target[6] = True
    for nat in ("min", "max"):
        got = robust(m, target, None, nat)
        want = exhaustive(m, target, None, nat)
        assert (got.lower <= want + 1e-8).all() and (want <= got.upper + 1e-8).all()
        np.testing.assert_allclose(got.values, want, atol=1e-7)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("ctrl,nature", [("max", "min"), ("max", "max"), ("min", "min"),
                                         ("min", "max")])
def test_imdp_matches_exhaustive_vertex_resolution(seed, ctrl, nature):
    rng = np.random.default_rng(100 + seed)
    m = random_interval_model(rng, 6, mdp=True)
    target = np.zeros(6, bool)
    target[5] = True
    got = R.robust_reachability_probabilities(m, target, ctrl=ctrl, nature=nature, env=ENV,
                                              scheduler=True)
    want = exhaustive(m, target, ctrl, nature)
    np.testing.assert_allclose(got.values, want, atol=1e-7)
    # the controller's scheduler achieves the value against the worst resolution
    ind = m.induced_interval_dtmc(got.scheduler)
    achieved = robust(ind, target, None, nature).values
    np.testing.assert_allclose(achieved[0], want[0], atol=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_bounded_matches_exhaustive(seed):
    rng = np.random.default_rng(200 + seed)
    m = random_interval_model(rng, 5, mdp=True)
    target = np.zeros(5, bool)
    target[4] = True
    true = np.ones(5, bool)
    vm = vertex_mdp(m)
    for opt in ("min", "max"):
        got = R.robust_bounded_until_probabilities(m, true, target, 3, ctrl=opt, nature=opt)
        want = bounded_until_probabilities(vm, true, target, 3, opt=opt).values
        np.testing.assert_allclose(got.values, want, atol=1e-12)


def test_rewards_match_exhaustive():
    rng = np.random.default_rng(7)
    m = random_interval_model(rng, 5, zero_lower=0.0)
    target = np.zeros(5, bool)
    target[4] = True
    vm = vertex_mdp(m)
    rew = np.ones(m.n_choices)
    for nat in ("min", "max"):
        got = R.robust_reachability_rewards(m, rew, target, nature=nat, env=ENV)
        want = reachability_rewards(vm, np.ones(vm.n_choices), target, opt=nat, env=ENV).values
        fin = np.isfinite(want)
        assert (np.isinf(got.values) == ~fin).all()
        np.testing.assert_allclose(got.values[fin], want[fin], rtol=1e-7)


# ----------------------------------------------------------------------------- property test
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 8), mdp=st.booleans())
def test_every_sampled_model_lies_inside_the_robust_bounds(seed, n, mdp):
    rng = np.random.default_rng(seed)
    m = random_interval_model(rng, n, mdp=mdp)
    target = np.zeros(n, bool)
    target[n - 1] = True
    lo = robust(m, target, "min" if mdp else None, "min")
    hi = robust(m, target, "max" if mdp else None, "max")
    for _ in range(3):
        d = sample_inside(m, rng)
        if mdp:
            vmin = reachability_probabilities(d, target, opt="min", env=ENV)
            vmax = reachability_probabilities(d, target, opt="max", env=ENV)
            assert (vmin.lower >= lo.lower - 1e-9).all()
            assert (vmax.upper <= hi.upper + 1e-9).all()
        else:
            v = reachability_probabilities(d, target, env=ENV)
            assert (v.lower >= lo.lower - 1e-9).all() and (v.upper <= hi.upper + 1e-9).all()


def test_worst_case_resolution_is_inside_and_attains_the_minimum():
    m = prism_test_model()
    goal = np.array([False, True, False, False])
    r = robust(m, goal, None, "min")
    P = R.worst_case_resolution(m, r.values, nature="min")
    d = Dtmc(P, initial_states=[0])
    assert m.contains(d)
    assert reachability_probabilities(d, goal).values[0] == pytest.approx(0.1)


# ----------------------------------------------------------------------------- io
def test_interval_files_round_trip(tmp_path):
    from mcadas.models.io import load_model, save_model

    rng = np.random.default_rng(3)
    for m in (prism_test_model(), random_interval_model(rng, 6, mdp=True)):
        for ext in (".tra", ".drn", ".npz"):
            path = tmp_path / f"m{ext}"
            save_model(m, path)
            back = load_model(path)
            assert type(back) is type(m)
            assert (back.lower != m.lower).nnz == 0 and (back.upper != m.upper).nnz == 0
            assert np.array_equal(back.group_starts, m.group_starts)


def test_prism_explicit_interval_syntax_and_errors(tmp_path):
    from mcadas.errors import FormatError
    from mcadas.models.io import load_model

    good = tmp_path / "g.tra"
    good.write_text("4 5\n0 1 [0.1,0.2]\n0 2 [ 0.8 , 0.9 ]\n1 1 [1,1]\n2 2 [1,1]\n3 3 [1,1]\n")
    (tmp_path / "g.lab").write_text('0="init" 1="a"\n0: 0\n1: 1\n')
    m = load_model(good)
    assert isinstance(m, IntervalDtmc)
    assert mcadas.check(m, 'Pmax=? [F "a"]').value == pytest.approx(0.2)
    bad = tmp_path / "b.tra"
    bad.write_text("4 5\n0 1 [0.1,0.2]\n0 2 [0.3,0.7]\n1 1 [1,1]\n2 2 [1,1]\n3 3 [1,1]\n")
    with pytest.raises(FormatError, match=r"b\.tra:2: the intervals of state 0 admit no "
                                          r"probability distribution: upper bounds sum"):
        load_model(bad)
    bad.write_text("2 2\n0 1 [0.6,0.5]\n1 1 [1,1]\n")
    with pytest.raises(FormatError, match=r"b\.tra:2: interval \[0\.6,0\.5\]"):
        load_model(bad)


def test_storm_reads_the_interval_drn_we_write(tmp_path):
    stormpy = pytest.importorskip("stormpy")
    from mcadas.models.io import save_model

    path = tmp_path / "m.drn"
    save_model(prism_test_model(), path)
    sm = stormpy.build_model_from_drn[stormpy.Interval](str(path))
    assert sm.nr_states == 4 and sm.nr_transitions == 5


def test_acyclic_pass_lets_a_minimising_controller_stay_forever():
    # state 0: choice 0 loops on 0 forever, choice 1 goes to the goal with [0.5, 1]
    m = IntervalMdp.from_arrays(3, [0, 0, 1, 2], [0, 1, 1, 2, 3], [0, 1, 2, 1, 2],
                                [1, 0.5, 0, 1, 1], [1, 1, 0.5, 1, 1], initial_states=[0])
    goal = np.array([False, True, False])
    assert R.robust_reachability_probabilities(m, goal, ctrl="min", nature="max",
                                               env=ENV).values[0] == 0.0
    r = R.robust_reachability_probabilities(m, goal, ctrl="max", nature="min", env=ENV,
                                            scheduler=True)
    assert r.values[0] == pytest.approx(0.5) and r.scheduler.choices[0] == 1
    assert r.method.startswith("acyclic")


# ----------------------------------------------------------------------------- PRISM language
def test_prism_language_interval_updates_and_renaming():
    from mcadas.prism import build

    text = """
dtmc
const double e = 0.1;
module A
  a : [0..2];
  [go] a=0 -> [0.5-e, 0.5+e] : (a'=1) + [0.5-e, 0.5+e] : (a'=2);
  [done] a>0 -> true;
endmodule
module B = A [a=b] endmodule
label "one" = a=1 & b=1;
"""
    m = build(text)
    assert isinstance(m, IntervalDtmc) and m.n_states == 5
    # synchronised, the two coins' intervals multiply (as in PRISM): each of the four
    # outcomes in [0.16, 0.36], and nature picks any distribution within them
    lo = mcadas.check(m, 'Pmin=? [F "one"]').value
    hi = mcadas.check(m, 'Pmax=? [F "one"]').value
    assert lo == pytest.approx(0.4 * 0.4) and hi == pytest.approx(0.6 * 0.6)


def test_prism_language_interval_errors():
    from mcadas.errors import PrismError
    from mcadas.prism import build

    with pytest.raises(PrismError, match="admit no distribution"):
        build("dtmc\nmodule M\n s:[0..1];\n [] s=0 -> [0.1,0.2]:(s'=1) + [0.1,0.2]:(s'=0);\n"
              " [] s=1 -> true;\nendmodule\n")
    with pytest.raises(PrismError, match=r"interval \[0\.5, 0\.4\] is empty"):
        build("dtmc\nmodule M\n s:[0..1];\n [] s=0 -> [0.5,0.4]:(s'=1) + [0.5,0.6]:(s'=0);\n"
              " [] s=1 -> true;\nendmodule\n")


# ----------------------------------------------------------------------------- zero-reward ECs
def _rr(m, rew, goal, **kw):
    return R.robust_reachability_rewards(m, np.asarray(rew, float), goal, env=ENV, **kw)


def test_rmin_idtmc_zero_reward_end_component_is_collapsed():
    """s0 -> s0 [0,1], s1 [0,1], s2 [0,1] at no cost; s1 -> goal costs 2, s2 -> goal 5.
    Staying in s0 forever never reaches the goal (infinite), so a minimising nature leaves,
    towards s1: Rmin = 2 (iterating from 0 would give 0).  A maximising nature stays: inf."""
    m = IntervalDtmc.from_arrays(4, [0, 0, 0, 1, 2, 3], [0, 1, 2, 3, 3, 3],
                                 [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1], initial_states=[0])
    goal = np.array([False, False, False, True])
    r = _rr(m, [0, 2, 5, 0], goal, nature="min")
    assert r.values.tolist() == [2.0, 2.0, 5.0, 0.0]
    assert r.lower.tolist() == r.upper.tolist() == [2.0, 2.0, 5.0, 0.0]
    assert "collapsed" in r.method
    assert np.isinf(_rr(m, [0, 2, 5, 0], goal, nature="max").values[0])
    # s0 must leave with probability at least 0.1 towards s2 per step: no end component
    m2 = IntervalDtmc.from_arrays(4, [0, 0, 0, 1, 2, 3], [0, 1, 2, 3, 3, 3],
                                  [0, 0, 0.1, 1, 1, 1], [1, 1, 1, 1, 1, 1], initial_states=[0])
    # x0 = min over p of p0 x0 + 2 p1 + 5 p2 with p2 >= 0.1: leave at once, 0.9*2 + 0.1*5
    assert _rr(m2, [0, 2, 5, 0], goal, nature="min").values[0] == pytest.approx(2.3, abs=1e-6)


def test_rminmin_imdp_two_state_zero_reward_end_component():
    """s0: a -> s1 (free), b -> goal (cost 4); s1: c -> s0 [0.2,1] / s2 [0,0.8] (free),
    d -> goal (cost 3); s2 -> goal (cost 1).  {s0, s1} is a zero-reward end component of
    the two minimisers; the cheapest way out is c's move to s2: Rminmin = 1 everywhere.
    The controller's scheduler plays a in s0 and c in s1."""
    m = IntervalMdp.from_arrays(4, [0, 0, 1, 1, 2, 3], [0, 1, 2, 2, 3, 4, 5],
                                [1, 3, 0, 2, 3, 3, 3], [1, 1, 0.2, 0, 1, 1, 1],
                                [1, 1, 1, 0.8, 1, 1, 1], initial_states=[0])
    goal = np.array([False, False, False, True])
    rew = [0, 4, 0, 3, 1, 0]
    r = _rr(m, rew, goal, ctrl="min", nature="min", scheduler=True)
    assert r.values.tolist() == [1.0, 1.0, 1.0, 0.0]
    assert r.scheduler.choices[:2].tolist() == [0, 0]
    # the scheduler is proper: its induced interval DTMC, nature minimising, costs 1 too
    ind = m.induced_interval_dtmc(r.scheduler.choices)
    rr = np.asarray(rew, float)[m.group_starts[:-1] + r.scheduler.choices]
    assert _rr(ind, rr, goal, nature="min").values.tolist() == [1.0, 1.0, 1.0, 0.0]
    # the same through PCTL (action rewards "r")
    from mcadas.models.model import RewardModel

    mr = m.with_(rewards={"r": RewardModel(action=np.asarray(rew, float))},
                 labels={"goal": goal})
    assert mcadas.check(mr, 'R{"r"}minmin=? [F "goal"]').value == 1.0


def test_mixed_game_zero_reward_end_component_single_state():
    """s0: r -> s0 [0,1] / goal [0,1] (free), e -> goal (cost 1).  Rminmax: against a
    maximising nature, r can loop forever (infinite), so the controller plays e and pays 1;
    iterating from 0 would report 0.  Rmaxmin: a minimising nature leaves r at once
    (staying forever would be infinite) for the goal, worth 0, so the controller plays e: 1.
    Rminmin: r leaves at no cost (0); Rmaxmax: r loops forever (infinite)."""
    m = IntervalMdp.from_arrays(2, [0, 0, 1], [0, 0, 1, 2], [0, 1, 1, 1], [0, 0, 1, 1],
                                [1, 1, 1, 1], initial_states=[0])
    goal = np.array([False, True])
    for c, n in (("min", "max"), ("max", "min")):
        r = _rr(m, [0, 1, 0], goal, ctrl=c, nature=n, scheduler=True)
        assert r.values.tolist() == r.lower.tolist() == r.upper.tolist() == [1.0, 0.0]
        assert r.scheduler.choices[0] == 1 and "strategy iteration" in r.method
    assert _rr(m, [0, 1, 0], goal, ctrl="min", nature="min").values[0] == 0.0
    assert np.isinf(_rr(m, [0, 1, 0], goal, ctrl="max", nature="max").values[0])


def _two_state_game():
    """s0: a -> s0 [0,1] / s1 [0,1] (free), b -> goal (cost 0.5);
    s1: c -> s0 [0,1] / goal [0,1] (free), d -> goal [0.5,1] / s2 [0,0.5] (cost 1);
    s2 -> goal (cost 2); goal absorbs."""
    m = IntervalMdp.from_arrays(4, [0, 0, 1, 1, 2, 3], [0, 0, 1, 2, 2, 3, 3, 4, 5],
                                [0, 1, 3, 0, 3, 3, 2, 3, 3], [0, 0, 1, 0, 0, 0.5, 0, 1, 1],
                                [1, 1, 1, 1, 1, 1, 0.5, 1, 1], initial_states=[0])
    return m, [0, 0.5, 0, 1, 2, 0], np.array([False, False, False, True])


def test_mixed_games_two_state_zero_reward_end_component():
    """By hand (s2 = 2 in every game; d is worth 1 + 0.5*2 = 2 against a maximising nature,
    1 against a minimising one, which sends all its mass to the goal).
    Rminmax: a lets nature hold the play in s0 forever (infinite), so s0 plays b: 0.5; in s1,
    c is worth max(s0, goal) = 0.5 < d = 2: [0.5, 0.5, 2, 0], scheduler (b, c).
    Rmaxmin: in s1, c is worth min(s0, goal) = 0 < d = 1, so s1 = 1; in s0, nature must
    eventually leave a for s1 (staying is infinite): a = 1 > b = 0.5: [1, 1, 2, 0],
    scheduler (a, d).  Iterating from 0 gives s0 = 0 and 0.5 (nature staying counts 0)."""
    m, rew, goal = _two_state_game()
    r = _rr(m, rew, goal, ctrl="min", nature="max", scheduler=True)
    np.testing.assert_allclose(r.values, [0.5, 0.5, 2, 0], rtol=1e-9)
    assert (r.lower <= [0.5, 0.5, 2, 0]).all() and ([0.5, 0.5, 2, 0] <= r.upper).all()
    assert r.scheduler.choices.tolist()[:2] == [1, 0]
    r = _rr(m, rew, goal, ctrl="max", nature="min", scheduler=True)
    np.testing.assert_allclose(r.values, [1, 1, 2, 0], rtol=1e-9)
    assert (r.lower <= [1, 1, 2, 0]).all() and ([1, 1, 2, 0] <= r.upper).all()
    assert r.scheduler.choices.tolist()[:2] == [0, 1]
    # the robust policies hold their values in their induced interval DTMCs
    for c, n, want in (("min", "max", [0.5, 0.5, 2, 0]), ("max", "min", [1, 1, 2, 0])):
        ch = _rr(m, rew, goal, ctrl=c, nature=n, scheduler=True).scheduler.choices
        ind = m.induced_interval_dtmc(ch)
        rr = np.asarray(rew, float)[m.group_starts[:-1] + ch]
        np.testing.assert_allclose(_rr(ind, rr, goal, nature=n).values, want, rtol=1e-9)
    # through PCTL
    from mcadas.models.model import RewardModel

    mr = m.with_(rewards={"r": RewardModel(action=np.asarray(rew, float))},
                 labels={"goal": goal})
    assert mcadas.check(mr, 'R{"r"}minmax=? [F "goal"]').value == pytest.approx(0.5)
    assert mcadas.check(mr, 'R{"r"}maxmin=? [F "goal"]').value == pytest.approx(1.0)
    assert mcadas.check(mr, 'R{"r"}minmin=? [F "goal"]').value == 0.0
    assert mcadas.check(mr, 'R{"r"}maxmax=? [F "goal"]').value == np.inf


def test_rminmax_graph_preserving_controller_end_component():
    """Intervals with positive lower bounds (what Storm needs for rewards).
    s0: a -> s0 [0.3,0.7] / s1 [0.3,0.7] (free), b -> goal [0.4,0.6] / s2 [0.4,0.6] (cost 2);
    s1: c -> s0 (free), d -> goal [0.5,0.9] / s2 [0.1,0.5] (cost 1); s2 -> goal (cost 3).
    (a, c) keeps the play in {s0, s1} forever at no cost (infinite).  Against a maximising
    nature: d = 1 + 0.5*3 = 2.5, b = 2 + 0.6*3 = 3.8; a then d leaves through d: s0 = s1 =
    2.5.  (Storm, stormpy 2.0, refuses R min on interval models in its sound mode: "We do not
    support computing upper reward bounds with interval models", so the oracle is the hand
    value.)"""
    m = IntervalMdp.from_arrays(4, [0, 0, 1, 1, 2, 3], [0, 0, 1, 1, 2, 3, 3, 4, 5],
                                [0, 1, 2, 3, 0, 2, 3, 3, 3], [.3, .3, .4, .4, 1, .1, .5, 1, 1],
                                [.7, .7, .6, .6, 1, .5, .9, 1, 1], initial_states=[0])
    goal = np.array([False, False, False, True])
    r = _rr(m, [0, 2, 0, 1, 3, 0], goal, ctrl="min", nature="max", scheduler=True)
    want = np.array([2.5, 2.5, 3, 0])
    assert (r.lower <= want + 1e-12).all() and (want <= r.upper + 1e-12).all()
    np.testing.assert_allclose(r.values, want, rtol=1e-6)
    assert r.scheduler.choices.tolist()[:2] == [0, 1]


def _mixed_against_enumeration(seed):
    """Oracle by enumeration: for every memoryless deterministic controller, nature's best
    response in the induced interval DTMC (a one-player problem, solved by the interval DTMC
    code: nature maximising needs no end-component handling, nature minimising collapses its
    zero-reward end components); Rminmax is the smallest of these values per state, Rmaxmin
    the largest.  Random models with many lower bounds 0 and zero rewards, so that the
    players can hold zero-reward end components."""
    rng = np.random.default_rng(500 + seed)
    n = int(rng.integers(3, 6))
    rs, r_i, c_i, lo_i, up_i, rew_l = [], [], [], [], [], []
    k = 0
    for s in range(n):
        if s == n - 1:                      # the goal
            rows = [([s], [1.0], [1.0], 0.0)]
        else:
            # an exit towards the goal at a cost, then 1-2 random rows, mostly free, with
            # lower bounds mostly 0 (nature may hold the play or leave)
            o = int(rng.integers(0, n - 1))
            rows = [([n - 1, o] if o != n - 1 else [n - 1], [0.5, 0.0][:1 + (o != n - 1)],
                     [1.0, 0.5][:1 + (o != n - 1)], float(rng.integers(1, 4)))]
            for _ in range(int(rng.integers(1, 3))):
                d = int(rng.integers(2, 4))
                succ = rng.choice(n, size=min(d, n), replace=False)
                pp = rng.dirichlet(np.ones(succ.size))
                lo = np.where(rng.random(succ.size) < 0.7, 0.0, pp * rng.uniform(0.3, 1))
                up = np.minimum(1.0, pp + rng.uniform(0.3, 1, succ.size))
                rows.append((list(succ), list(lo), list(up),
                             0.0 if rng.random() < 0.7 else float(rng.integers(1, 3))))
        for succ, lo, up, rw in rows:
            rs.append(s)
            r_i.extend([k] * len(succ))
            c_i.extend(succ)
            lo_i.extend(lo)
            up_i.extend(up)
            rew_l.append(rw)
            k += 1
    m = IntervalMdp.from_arrays(n, rs, r_i, c_i, lo_i, up_i, initial_states=[0])
    rew = np.array(rew_l)
    goal = np.zeros(n, bool)
    goal[n - 1] = True
    counts = np.diff(m.group_starts)
    hit = 0
    for c, nat in (("min", "max"), ("max", "min")):
        got = _rr(m, rew, goal, ctrl=c, nature=nat)
        hit += "strategy iteration" in got.method
        best = None
        for ch in itertools.product(*[range(k) for k in counts]):
            ch = np.array(ch)
            ind = m.induced_interval_dtmc(ch)
            v = _rr(ind, rew[m.group_starts[:-1] + ch], goal, nature=nat).values
            best = v if best is None else (np.minimum(best, v) if c == "min"
                                           else np.maximum(best, v))
        fin = np.isfinite(best)
        assert (np.isfinite(got.values) == fin).all(), f"seed {seed} {c}{nat}"
        np.testing.assert_allclose(got.values[fin], best[fin], rtol=1e-5, atol=1e-9,
                                   err_msg=f"seed {seed} R{c}{nat}")
        assert (got.lower[fin] <= best[fin] * (1 + 1e-6) + 1e-9).all()
        assert (best[fin] <= got.upper[fin] * (1 + 1e-6) + 1e-9).all()
    return hit


def test_mixed_games_equal_the_best_memoryless_controller():
    # seeds whose games take the zero-reward end-component path (most of 0..39 do, and all
    # 40 agree with the enumeration; these keep the test short)
    seeds = (0, 1, 5, 6, 9, 11, 12, 15)
    assert sum(_mixed_against_enumeration(s) for s in seeds) == 14


# ----------------------------------------------------------------------------- Storm oracle
def _storm_interval_values(stormpy, path, prop, mode):
    """Storm's robust values on all states.  Storm checks interval models by robust value
    iteration only (its sound and exact environments fall back to it: "switching to robust
    value iteration"; the exact one stops around 1e-6), so the absolute precision is set to
    1e-12 and the comparison allows 1e-8."""
    import stormpy.environments as E

    env = E.sound()
    mm = env.solver().min_max
    mm = mm() if callable(mm) else mm
    mm.precision = stormpy.Rational(1e-12)
    mm.relative_termination_criterion = False
    sm = stormpy.build_model_from_drn[stormpy.Interval](str(path))
    r = stormpy.model_checking(sm, stormpy.parse_properties(prop)[0],
                               uncertainty_resolution_mode=mode, environment=env)
    return np.array([r.get_value(s) for s in range(sm.nr_states)])


@pytest.mark.parametrize("seed", range(8))
def test_storm_agrees_on_random_interval_models(seed, tmp_path):
    """Random interval DTMCs and MDPs with positive lower bounds (Storm needs intervals that
    keep the graph) and cycles: every state's value of Pmin/Pmax (IDTMC) and of
    Pmaxmin/Pmaxmax/Pminmax/Pminmin (IMDP) against Storm's robust and cooperative modes."""
    stormpy = pytest.importorskip("stormpy")
    from mcadas.models.io import save_model

    U = stormpy.UncertaintyResolutionMode
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(5, 12))
    for mdp in (False, True):
        m = random_interval_model(rng, n, mdp=mdp, zero_lower=0.0)
        goal = np.zeros(n, bool)
        goal[n - 1] = True
        m = m.with_(labels={"goal": goal})
        path = tmp_path / f"m{int(mdp)}.drn"
        save_model(m, path)
        if mdp:
            cases = [(c, nat, f"P{c}=? [F \"goal\"]", U.ROBUST if c != nat else U.COOPERATIVE)
                     for c in ("min", "max") for nat in ("min", "max")]
        else:
            cases = [(None, nat, "P=? [F \"goal\"]", U.MINIMIZE if nat == "min" else U.MAXIMIZE)
                     for nat in ("min", "max")]
        for c, nat, prop, mode in cases:
            want = _storm_interval_values(stormpy, path, prop, mode)
            got = robust(m, goal, c, nat)
            assert (got.lower <= got.upper).all()
            np.testing.assert_allclose(got.values, want, atol=1e-8, rtol=0,
                                       err_msg=f"seed {seed} mdp={mdp} {c}/{nat}")


@pytest.mark.parametrize("nature", ["min", "max"])
def test_cached_resolution_equals_the_fresh_greedy(nature):
    """q_cached re-sorts only the rows whose order broke; it must agree with a fresh greedy
    on every iterate, whether the values converge, jump or tie."""
    rng = np.random.default_rng(7)
    m = random_interval_model(rng, 60, mdp=True, zero_lower=0.3)
    rows = np.arange(m.n_choices)
    op = R.RobustBellman(m, rows, nature, "min")
    x = rng.random(m.n_states)
    for it in range(30):
        if it % 7 == 3:
            x = rng.random(m.n_states)                 # a jump: many orders break
        elif it % 7 == 5:
            x = np.round(x, 1)                         # ties
        else:
            x = 0.5 * x + 0.5 * rng.random(m.n_states) * 0.1
        np.testing.assert_allclose(op.q_cached(x, "s"), op.q(x), rtol=0, atol=1e-13)


@pytest.mark.parametrize("nature", ["min", "max"])
def test_cached_resolution_on_converging_iterates_and_wide_rows(nature):
    """The slot skips checks whose margin cannot have been used up by how far x moved since
    the last full check; on slowly converging iterates (most steps skip the full check),
    rows of up to 12 successors (the sorting path), point entries inside interval rows and
    repeated values, every step must equal the fresh greedy."""
    rng = np.random.default_rng(11)
    n = 80
    rs, r_i, c_i, lo_i, up_i = [], [], [], [], []
    k = 0
    for s in range(n):
        for _ in range(int(rng.integers(1, 3))):
            d = int(rng.choice([2, 3, 5, 12]))
            succ = rng.choice(n, size=d, replace=False)
            p = rng.dirichlet(np.ones(d))
            lo = p * rng.uniform(0.2, 1, d)
            up = np.minimum(1.0, p * rng.uniform(1, 2, d))
            point = rng.random(d) < 0.2
            lo[point] = up[point] = p[point]
            rs.append(s)
            r_i.extend([k] * d)
            c_i.extend(succ)
            lo_i.extend(lo)
            up_i.extend(up)
            k += 1
    m = IntervalMdp.from_arrays(n, rs, r_i, c_i, lo_i, up_i, initial_states=[0])
    op = R.RobustBellman(m, np.arange(m.n_choices), nature, "max")
    limit = rng.random(n)
    limit[:10] = 0.5                                    # ties among the limit values
    noise = rng.standard_normal(n)
    for it in range(120):
        x = limit + noise * 0.8 ** it
        if it == 60:
            noise = rng.standard_normal(n)              # a jump in the middle
        np.testing.assert_allclose(op.q_cached(x, "s"), op.q(x), rtol=0, atol=1e-13)
    # and after convergence, the same vector again and again
    for _ in range(3):
        np.testing.assert_allclose(op.q_cached(limit, "s"), op.q(limit), rtol=0, atol=1e-13)


@pytest.mark.parametrize("nature", ["min", "max"])
def test_seeded_slot_equals_the_fresh_greedy(nature):
    # the certification's exact steps start from a copy of another slot's resolution
    # (seed_slot): every step must still be the exact robust step, and the source slot
    # must not change with the copy
    rng = np.random.default_rng(21)
    m = random_interval_model(rng, 60, mdp=True, zero_lower=0.3)
    op = R.RobustBellman(m, np.arange(m.n_choices), nature, "min")
    x = rng.random(m.n_states)
    for _ in range(5):
        op(x, "src", stale=True)
        x = 0.7 * x + 0.3 * rng.random(m.n_states)
    before = op._slots["src"]["P"].data.copy()
    op.seed_slot("copy", "src")
    for it in range(25):
        x = rng.random(m.n_states) if it % 6 == 2 else 0.5 * x + 0.05 * rng.random(m.n_states)
        np.testing.assert_allclose(op.q_cached(x, "copy"), op.q(x), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(op._slots["src"]["P"].data, before)


def test_solve_with_known_successors_of_one_value_by_hand():
    # state 0: to goals 1 and 2 in [0.1, 0.3] each, to the sink 3 in [0.2, 0.6], to itself
    # in [0.1, 0.5] (a wide self-loop: iterated, on columns where the two goals share one).
    # Max nature: goals 0.3 + 0.3, the rest 0.2 on the loop: x = 0.6 + 0.2 x, x = 0.75.
    # Min nature: sink 0.6, loop 0.2, goals 0.1 + 0.1: x = 0.2 + 0.2 x, x = 0.25.
    m = IntervalDtmc.from_arrays(4, [0, 0, 0, 0, 1, 2, 3], [1, 2, 3, 0, 1, 2, 3],
                                 [0.1, 0.1, 0.2, 0.1, 1, 1, 1],
                                 [0.3, 0.3, 0.6, 0.5, 1, 1, 1], initial_states=[0])
    goal = np.array([False, True, True, False])
    hi, lo = robust(m, goal, None, "max"), robust(m, goal, None, "min")
    assert hi.method.startswith("interval") and lo.method.startswith("interval")
    assert hi.lower[0] <= 0.75 <= hi.upper[0] and hi.upper[0] - hi.lower[0] <= 1e-9
    assert lo.lower[0] <= 0.25 <= lo.upper[0] and lo.upper[0] - lo.lower[0] <= 1e-9
    np.testing.assert_array_equal(hi.values[1:], [1, 1, 0])


# ----------------------------------------------------------------------------- amortised steps
def _synthetic_interval_mdp(n, seed):
    """Every row an interval row with 3 successors at random places (cyclic), one row per
    state (the synthetic model of benchmarks/bench_robust.py, small)."""
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(n), 3)
    cols = ((rng.integers(0, n, size=n)[:, None]
             + np.arange(3)[None, :] * rng.integers(1, n // 3, size=n)[:, None]) % n).ravel()
    p = rng.dirichlet(np.ones(3), size=n).ravel()
    return IntervalMdp.from_arrays(n, np.arange(n), rows, cols, p * 0.8,
                                   np.minimum(1.0, p * 1.2), initial_states=[0])


@pytest.mark.parametrize("nature", ["max", "min"])
def test_stale_steps_bound_the_robust_steps_from_their_sound_side(nature):
    # a fixed resolution is one nature strategy: its step is <= the robust step of a
    # maximising nature (>= for a minimising one), so iterates from 0 stay below (above)
    # the exact robust iterates, step by step
    m = _synthetic_interval_mdp(300, 3)
    target = np.random.default_rng(4).random(300) < 0.05
    op = R.RobustBellman(m, np.arange(m.n_choices), nature, "min")
    xe = target.astype(float)
    xs = xe.copy()
    for _ in range(60):
        xe, xs = op(xe, "exact"), op(xs, "stale", stale=True)
        xe[target] = xs[target] = 1.0
        if nature == "max":
            assert (xs <= xe + 1e-12).all()
        else:
            assert (xs >= xe - 1e-12).all()
    st_ = op._slots["stale"]
    assert st_["every"] > 0                     # some steps did skip the check


@pytest.mark.parametrize("nature", ["max", "min"])
def test_amortised_solve_agrees_with_exact_steps(monkeypatch, nature):
    m = _synthetic_interval_mdp(3000, 5)
    u = np.random.default_rng(6).random(3000)
    phi, psi = u < 0.98, u < 0.01
    ctrl = "min"
    got = R.robust_until_probabilities(m, phi, psi, nature=nature, ctrl=ctrl)
    assert got.method.startswith("interval") and got.iterations > 50   # iterated
    monkeypatch.setattr(R, "_AMORTISE", False)
    want = R.robust_until_probabilities(m, phi, psi, nature=nature, ctrl=ctrl)
    # both are sound brackets of the same values: they overlap and lie within the precision
    assert (got.lower <= want.upper + 1e-12).all() and (want.lower <= got.upper + 1e-12).all()
    assert float(np.max(got.upper - got.lower)) <= 1e-6 + 1e-12
    np.testing.assert_allclose(got.values, want.values, atol=2e-6)


# ------------------------------------------- a minimising nature: the verified lower bound
def _two_row_model(self_loop=False):
    """State 0 (1 is the goal, 2 fails), two interval rows:
    A: 0->0 [0.2, 0.6], 0->1 [0.1, 0.5], 0->2 [0.2, 0.4].  Nature (min) first gives every
       successor its lower bound (0.5 in all), then the rest to the lowest values: fail up to
       0.4, then 0.3 to the self-loop: p = (0.5, 0.1, 0.4), value 0.1 / 0.5 = 1/5.
    B: 0->0 [0.5, 0.7], 0->1 [0.05, 0.2], 0->2 [0.2, 0.4]: lower bounds 0.75, fail up to
       0.4, 0.05 to the self-loop: p = (0.55, 0.05, 0.4), value 0.05 / 0.45 = 1/9
       (the other vertex with goal at 0.05, p = (0.7, 0.05, 0.25), gives 1/6).
    Pminmin = 1/9 (row B), Pmaxmin = 1/5 (row A).  ``self_loop``: a third row 0->0 (point 1),
    which a maximising controller may take forever (value 0 for it)."""
    rs = [0, 0, 1, 2]
    r = [0, 0, 0, 1, 1, 1, 2, 3]
    c = [0, 1, 2, 0, 1, 2, 1, 2]
    lo = [0.2, 0.1, 0.2, 0.5, 0.05, 0.2, 1, 1]
    up = [0.6, 0.5, 0.4, 0.7, 0.2, 0.4, 1, 1]
    if self_loop:
        rs = [0, 0, 0, 1, 2]
        r = [0, 0, 0, 1, 1, 1, 2, 3, 4]
        c = c[:6] + [0, 1, 2]
        lo = lo[:6] + [1, 1, 1]
        up = up[:6] + [1, 1, 1]
    return IntervalMdp.from_arrays(3, rs, r, c, lo, up, initial_states=[0])


@pytest.mark.parametrize("ctrl,expected", [("min", 1 / 9), ("max", 1 / 5)])
def test_minimising_nature_lower_bound_is_a_verified_guess(ctrl, expected):
    # only the upper iterate runs (stale resolutions); the lower bound is u - delta checked
    # with exact robust steps (l <= Phi(l)), so no lower iterate is needed
    m = _two_row_model()
    goal = np.array([False, True, False])
    got = robust(m, goal, ctrl, "min")
    assert got.method == "interval (robust, verified lower bound)"
    assert got.accuracy == "bounded"
    assert got.lower[0] <= expected <= got.upper[0]
    assert got.upper[0] - got.lower[0] <= 1e-10
    assert got.iterations > 5                      # a cycle: iterated, not one pass


@pytest.mark.parametrize("ctrl,expected", [("min", 1 / 9), ("max", 1 / 5)])
def test_lower_bound_guess_above_the_value_is_rejected_and_retried(monkeypatch, ctrl,
                                                                   expected):
    # the first certification gets an upper iterate raised by 1e-3 on the maybe-state: its
    # guesses u - delta are above the value, so no guess may pass (soundness); the solver
    # iterates on and the next certification (from the true iterate) succeeds
    real = R._certify_lower
    calls = []

    def wrapped(op, z, m, *a, **kw):
        if not calls:
            z = z.copy()
            z[:m] += 1e-3
        out = real(op, z, m, *a, **kw)
        calls.append(None if out is None else out[:m].copy())
        return out

    monkeypatch.setattr(R, "_certify_lower", wrapped)
    got = robust(_two_row_model(), np.array([False, True, False]), ctrl, "min")
    assert len(calls) == 2 and calls[0] is None
    assert calls[1] is not None and calls[1][0] <= expected
    assert got.method == "interval (robust, verified lower bound)"
    assert got.lower[0] <= expected <= got.upper[0]
    assert got.upper[0] - got.lower[0] <= 1e-10


def test_maximising_controller_end_component_falls_back_to_the_lower_iterate():
    # with the point self-loop row the upper iterate stays at 1 (the controller may stay
    # forever as far as the upper bound knows), the controller's rows for it are the
    # self-loop, whose value is 0: no guess verifies, and after two failures the exact lower
    # iterate from 0 runs as before; the value is still Pmaxmin = 1/5
    m = _two_row_model(self_loop=True)
    goal = np.array([False, True, False])
    got = robust(m, goal, "max", "min")
    assert got.method == "interval (robust, verified upper bound)"
    assert got.lower[0] <= 1 / 5 <= got.upper[0]
    assert got.upper[0] - got.lower[0] <= 1e-10
    # a minimising controller stays in the self-loop: 0, by the graph precomputation
    assert robust(m, goal, "min", "min").values[0] == 0.0


@pytest.mark.parametrize("ctrl", ["min", "max"])
def test_verified_lower_bounds_contain_the_exhaustive_values(ctrl):
    # random interval MDPs (lower bounds 0 on a third of the entries): wherever the new path
    # answers, its bounds contain the exhaustive vertex resolution's values
    used = 0
    for seed in range(24):
        rng = np.random.default_rng(300 + seed)
        m = random_interval_model(rng, 6, mdp=True)
        target = np.zeros(6, bool)
        target[5] = True
        got = robust(m, target, ctrl, "min")
        want = exhaustive(m, target, ctrl, "min")
        assert (got.lower <= want + 1e-12).all() and (want <= got.upper + 1e-12).all()
        used += got.method == "interval (robust, verified lower bound)"
    assert used >= 5

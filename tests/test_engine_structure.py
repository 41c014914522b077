"""The engine's building blocks after the split: the declared method table, the one graph
toolbox (Kahn peeling, SCC condensation, bottom SCCs), the one layered acyclic pass, the
one numeric result type and the solver settings' errors."""

from fractions import Fraction

import numpy as np
import pytest

from mcadas.engine import (METHOD_TABLE, METHODS, Accuracy, NumericResult, SolverEnv,
                           bottom_sccs, reachability_probabilities,
                           reachability_probabilities_many, until_probabilities, weakest)
from mcadas.engine import graph
from mcadas.engine.acyclic import acyclic_layers, acyclic_solve, layer_plan, layered_pass
from mcadas.engine.dispatch import solve_system
from mcadas.engine.system import make_system
from mcadas.errors import OptionError, UnsupportedError, UserError
from mcadas.models import ModelBuilder


def _mdp(spec, init="s0"):
    b = ModelBuilder("mdp")
    for s, choices in spec.items():
        for a, dist in choices:
            b.add_choice(s, dist, action=a)
    return b, b.build(initial=init)


def _dtmc(spec, init="s0"):
    b = ModelBuilder("dtmc")
    for s, dist in spec.items():
        for t, p in dist.items():
            b.add_transition(s, t, p)
    return b, b.build(initial=init)


# ------------------------------------------------------------------------------ graph
def test_peel_layers_by_hand():
    # 0 -> 1 -> 3, 0 -> 2 -> 3, 4 -> 4 (self-loop), 5 <-> 6 (cycle)
    src = np.array([0, 0, 1, 2, 4, 5, 6])
    dst = np.array([1, 2, 3, 3, 4, 6, 5])
    layer = graph.peel_layers(7, src, dst)
    assert layer.tolist() == [2, 1, 1, 0, -1, -1, -1]


def test_peel_layers_counts_parallel_edges():
    # two parallel edges 0 -> 1: 0 is peeled only after 1, once both are accounted for
    layer = graph.peel_layers(2, np.array([0, 0]), np.array([1, 1]))
    assert layer.tolist() == [1, 0]


def test_condensation_layers_by_hand():
    # SCC {0, 1} -> SCC {2} -> SCC {3, 4}; node 5 isolated
    src = np.array([0, 1, 1, 2, 3, 4])
    dst = np.array([1, 0, 2, 3, 4, 3])
    layer, n = graph.condensation_layers(6, src, dst)
    assert n == 3
    assert layer.tolist() == [2, 2, 1, 0, 0, 0]


def test_bottom_sccs_by_hand():
    # 0 -> {1, 2}; {1} absorbing; {2, 3} closed cycle; 4 has no successor
    src = np.array([0, 0, 1, 2, 3])
    dst = np.array([1, 2, 1, 3, 2])
    lab = bottom_sccs(5, src, dst)
    assert lab[0] == -1
    assert lab[1] >= 0 and lab[4] >= 0 and lab[2] >= 0
    assert lab[2] == lab[3] and len({lab[1], lab[2], lab[4]}) == 3
    assert sorted(set(lab[lab >= 0].tolist())) == [0, 1, 2]


def test_bscc_labels_of_a_model_agree_with_bottom_sccs():
    b, m = _dtmc({"s0": {"a": 0.5, "c": 0.5}, "a": {"a": 1}, "c": {"d": 1}, "d": {"c": 1}})
    lab = graph.bscc_labels(m)
    assert lab[b.state("s0")] == -1
    assert lab[b.state("c")] == lab[b.state("d")] != lab[b.state("a")]


# ------------------------------------------------------------------------------ method table
def test_method_table_declares_every_method():
    assert set(METHOD_TABLE) == set(METHODS)
    for name, spec in METHOD_TABLE.items():
        assert spec.name == name
        assert isinstance(spec.guarantees, Accuracy)
        assert spec.dtmc or spec.mdp
    assert not METHOD_TABLE["linear"].mdp and not METHOD_TABLE["elimination"].mdp
    assert METHOD_TABLE["value"].guarantees == "estimated"
    assert "acyclic" in METHOD_TABLE["acyclic"].needs


@pytest.mark.parametrize("method", [m for m in METHODS])
def test_every_method_reports_at_most_its_declared_accuracy(method):
    # a cyclic MDP: x = 0.5 x' + 0.25 (goal) ...; Pmax from s0 = 1/2 (via a), Pmin = 1/3
    b, m = _mdp({"s0": [("a", {"s1": 0.5, "goal": 0.5}), ("b", {"s1": 2 / 3, "goal": 1 / 3})],
                 "s1": [("c", {"s0": 0.5, "fail": 0.5})],
                 "goal": [("g", {"goal": 1})], "fail": [("f", {"fail": 1})]})
    target = np.zeros(m.n_states, bool)
    target[b.state("goal")] = True
    spec = METHOD_TABLE[method]
    env = SolverEnv(method=method)
    if not spec.mdp or "acyclic" in spec.needs:
        with pytest.raises(UnsupportedError):
            until_probabilities(m, np.ones(m.n_states, bool), target, opt="max", env=env)
        return
    r = until_probabilities(m, np.ones(m.n_states, bool), target, opt="max", env=env)
    assert r.accuracy.rank >= spec.guarantees.rank
    # Pmax: x0 = 0.5 + 0.25 x0  ->  x0 = 2/3
    assert r.values[b.state("s0")] == pytest.approx(float(Fraction(2, 3)), abs=1e-5)


def test_solve_system_refuses_a_dtmc_method_on_an_mdp():
    b, m = _mdp({"s0": [("a", {"s0": 0.5, "goal": 0.5}), ("b", {"goal": 1})],
                 "goal": [("g", {"goal": 1})]})
    maybe = np.zeros(m.n_states, bool)
    maybe[b.state("s0")] = True
    known = np.zeros(m.n_states)
    known[b.state("goal")] = 1.0
    system = make_system(m, maybe, known)
    with pytest.raises(UnsupportedError, match="DTMCs only"):
        solve_system(system, "max", SolverEnv(method="linear"))


# ------------------------------------------------------------------------------ layered pass
def _chain():
    # s0 -> s1 (1/2), s2 (1/4), self (1/4); s1 -> goal (1/3), fail (2/3); s2 -> goal
    return _dtmc({"s0": {"s1": 0.5, "s2": 0.25, "s0": 0.25}, "s1": {"goal": 1 / 3, "fail": 2 / 3},
                   "s2": {"goal": 1}, "goal": {"goal": 1}, "fail": {"fail": 1}})


def test_one_layered_pass_serves_the_single_and_the_batched_solve():
    b, m = _chain()
    n = m.n_states
    goal = np.zeros(n, bool)
    goal[b.state("goal")] = True
    fail = np.zeros(n, bool)
    fail[b.state("fail")] = True
    many = reachability_probabilities_many(m, np.stack([goal, fail], axis=1))
    # by hand: P(F goal | s0) = (1/2 * 1/3 + 1/4) / (3/4) = 5/9; P(F fail | s0) = 4/9
    assert many.values[b.state("s0"), 0] == pytest.approx(5 / 9, abs=1e-15)
    assert many.values[b.state("s0"), 1] == pytest.approx(4 / 9, abs=1e-15)
    assert many.accuracy is Accuracy.EXACT
    single = reachability_probabilities(m, goal)
    assert np.array_equal(single.values, many.values[:, 0])
    # the same pass on a system with a right-hand side
    maybe = ~(goal | fail)
    system = make_system(m, maybe, goal.astype(float))
    layers = acyclic_layers(system)
    x = layered_pass(layer_plan(system, layers), None)
    assert x == pytest.approx(acyclic_solve(system, None, layers)[0], abs=1e-15)


def test_acyclic_layers_refuse_a_longer_cycle():
    b, m = _dtmc({"s0": {"s1": 0.5, "goal": 0.5}, "s1": {"s0": 0.5, "goal": 0.5},
                  "goal": {"goal": 1}})
    maybe = np.zeros(m.n_states, bool)
    maybe[[b.state("s0"), b.state("s1")]] = True
    assert acyclic_layers(make_system(m, maybe, np.zeros(m.n_states))) is None


def test_a_layer_hint_is_used_when_it_holds_and_ignored_when_it_does_not():
    from mcadas.models.model import LAYER_HINT

    b, m = _chain()
    n = m.n_states
    goal = np.zeros(n, bool)
    goal[b.state("goal")] = True
    s0, s1, s2, g, f = (b.state(x) for x in ("s0", "s1", "s2", "goal", "fail"))
    # a valid hint with gaps: s0 (7) above s1 (4) and s2 (3), which lie above goal/fail (0)
    hint = np.zeros(n, np.int64)
    hint[[s0, s1, s2, g, f]] = [7, 4, 3, 0, 0]
    object.__setattr__(m, LAYER_HINT, hint)
    system = make_system(m, np.ones(n, bool), np.zeros(n))
    layers = acyclic_layers(system)
    # its values renumbered 0, 1, 2, 3 (the self-loop of s0 does not count)
    assert layers[[s0, s1, s2, g, f]].tolist() == [3, 2, 1, 0, 0]
    # a hint that a transition climbs (s1 below goal) is not taken: Kahn's layers instead
    bad = hint.copy()
    bad[s1] = -1
    object.__setattr__(m, LAYER_HINT, bad)
    got = acyclic_layers(make_system(m, np.ones(n, bool), np.zeros(n)))
    assert got[s1] > got[g] and got[s0] > got[s1]
    # whichever layers the pass takes: P(F goal | s0) = 5/9 by hand, and the same bits
    vals = []
    for h in (hint, bad, None):
        _, mm = _chain()
        if h is not None:
            object.__setattr__(mm, LAYER_HINT, h)
        vals.append(reachability_probabilities(mm, goal).values)
    assert vals[0][s0] == pytest.approx(5 / 9, abs=1e-15)
    assert np.array_equal(vals[0], vals[2]) and np.array_equal(vals[1], vals[2])


def test_induced_chains_keep_the_layer_hint():
    from mcadas.models.model import LAYER_HINT

    b, m = _mdp({"s0": [("a", {"s1": 1.0}), ("b", {"s2": 1.0})], "s1": [("c", {"s1": 1.0})],
                 "s2": [("d", {"s2": 1.0})]})
    hint = np.zeros(m.n_states, np.int64)
    hint[b.state("s0")] = 2
    hint[[b.state("s1"), b.state("s2")]] = 1
    object.__setattr__(m, LAYER_HINT, hint)
    d = m.induced_dtmc(np.zeros(m.n_states, np.int64))
    assert d.__dict__[LAYER_HINT] is hint


def test_distinct_keeps_each_value_once():
    slot = np.full(10, 7, np.int64)          # stale scratch content must not matter
    got = graph.distinct(np.array([3, 1, 3, 0, 1, 9, 9]), slot)
    assert sorted(got.tolist()) == [0, 1, 3, 9]
    assert graph.distinct(np.zeros(0, np.int64), slot).size == 0


def test_scc_blocks_merge_acyclic_layers_and_the_topological_solve_uses_them():
    from mcadas.engine.topological import scc_blocks
    # c, b: acyclic (two layers) below the cycle d <-> e, below s0
    b, m = _mdp({"c": [("x", {"goal": 0.5, "fail": 0.5})],
                 "b": [("x", {"c": 0.5, "goal": 0.5}), ("y", {"c": 1})],
                 "d": [("x", {"e": 0.5, "b": 0.5})],
                 "e": [("x", {"d": 0.5, "goal": 0.5}), ("y", {"b": 1})],
                 "s0": [("x", {"d": 1}), ("y", {"c": 0.5, "fail": 0.5})],
                 "goal": [("g", {"goal": 1})], "fail": [("f", {"fail": 1})]})
    names = ["c", "b", "d", "e", "s0"]
    maybe = np.zeros(m.n_states, bool)
    maybe[[b.state(s) for s in names]] = True
    known = np.zeros(m.n_states)
    known[b.state("goal")] = 1.0
    system = make_system(m, maybe, known)
    block, nb, trivial = scc_blocks(system)
    pos = {s: int(np.searchsorted(system.states, b.state(s))) for s in names}
    # layers 0-1 (c, b) merge into block 0; the cycle is block 1; s0 block 2
    assert nb == 3 and trivial == pytest.approx(3 / 5)
    assert [int(block[pos[s]]) for s in names] == [0, 0, 1, 1, 2]
    # by hand: c = 1/2, b = 3/4, e = 11/12 (e = d/2 + 1/2, d = e/2 + 3/8), d = s0 = 5/6
    r = solve_system(system, "max", SolverEnv(method="topological"))
    want = {"c": 1 / 2, "b": 3 / 4, "d": 5 / 6, "e": 11 / 12, "s0": 5 / 6}
    for s in names:
        assert r.lower[pos[s]] - 1e-9 <= want[s] <= r.upper[pos[s]] + 1e-9
        assert r.values[pos[s]] == pytest.approx(want[s], abs=1e-6)
    assert r.accuracy in (Accuracy.EXACT, Accuracy.BOUNDED)


# ------------------------------------------------------------------------------ result type
def test_numeric_result_accuracy_is_an_enum_compatible_with_strings():
    r = NumericResult(np.array([0.5]), accuracy="bounded")
    assert r.accuracy is Accuracy.BOUNDED
    assert r.accuracy == "bounded" and str(r.accuracy) == "bounded"
    assert f"{r.accuracy}" == "bounded" and r.accuracy in {"bounded"}
    assert r.lower is r.values and r.upper is r.values
    assert weakest("exact", "estimated", Accuracy.BOUNDED) is Accuracy.ESTIMATED
    with pytest.raises(ValueError, match="bad accuracy tag"):
        NumericResult(np.array([0.5]), accuracy="roughly")


# ------------------------------------------------------------------------------ settings
@pytest.mark.parametrize("kw", [{"method": "x"}, {"precision": 2.0}, {"precision": 1e-20},
                                {"max_iterations": 0}])
def test_bad_solver_settings_raise_a_value_error_from_the_error_tree(kw):
    with pytest.raises(ValueError) as e:
        SolverEnv(**kw)
    assert isinstance(e.value, OptionError) and isinstance(e.value, UserError)


def test_unknown_method_names_the_choices():
    with pytest.raises(OptionError, match="unknown method 'x'; choose one of auto, "):
        SolverEnv(method="x")


def test_check_result_is_built_from_the_one_numeric_result():
    import json

    import mcadas
    from mcadas.pctl import parse_property
    from mcadas.pctl.checker import Checker

    b = ModelBuilder("dtmc")
    for s, dist in {"s0": {"s1": 0.5, "s2": 0.25, "s0": 0.25},
                    "s1": {"goal": 1 / 3, "fail": 2 / 3}, "s2": {"goal": 1},
                    "goal": {"goal": 1}, "fail": {"fail": 1}}.items():
        for t, p in dist.items():
            b.add_transition(s, t, p)
    b.add_label("goal", ["goal"])
    m = b.build(initial="s0")
    res, value = Checker(m).evaluate(parse_property('P=? [F "goal"]'))
    assert isinstance(res, NumericResult) and res.accuracy is Accuracy.EXACT
    assert value == pytest.approx(5 / 9, abs=1e-15)
    cr = mcadas.check(m, 'P=? [F "goal"]')
    assert cr.accuracy is Accuracy.EXACT and cr.value == value
    assert json.loads(json.dumps(cr.to_json()))["accuracy"] == "exact"
    many = mcadas.check_many(m, ['P=? [F "goal"]', 'P=? [F "goal" | false]'])
    assert [c.value for c in many] == [value, value]
    assert all(c.accuracy is Accuracy.EXACT for c in many)
    assert many[0].method == "acyclic (batched)"
    boolean = mcadas.check(m, 'P>=0.5 [F "goal"]')
    assert boolean.value is True and boolean.lower is None


def test_policy_iteration_honours_max_iterations():
    from mcadas.engine.solvers import policy_iteration
    from mcadas.errors import NotConvergedError
    # Pmin: starting from a (0.5 + 0.25 x), b (1/3 + x/3) is optimal with x = 1/2, so policy
    # iteration needs two evaluations
    b, m = _mdp({"s0": [("a", {"s1": 0.5, "goal": 0.5}), ("b", {"s1": 2 / 3, "goal": 1 / 3})],
                 "s1": [("c", {"s0": 0.5, "fail": 0.5})],
                 "goal": [("g", {"goal": 1})], "fail": [("f", {"fail": 1})]})
    maybe = np.zeros(m.n_states, bool)
    maybe[[b.state("s0"), b.state("s1")]] = True
    known = np.zeros(m.n_states)
    known[b.state("goal")] = 1.0
    system = make_system(m, maybe, known)
    start = np.zeros(system.m, np.int64)          # row a in s0, c in s1
    with pytest.raises(NotConvergedError, match="policy iteration did not stabilise in 1 ") as e:
        policy_iteration(system, "min", start, SolverEnv(max_iterations=1))
    assert e.value.iterations == 1
    x, choice, it = policy_iteration(system, "min", start, SolverEnv(max_iterations=2))
    assert it == 2 and x[list(system.states).index(b.state("s0"))] == pytest.approx(0.5)


def _random_system(rng, m, max_choices, density, skewed=False):
    """A random System with 1..max_choices rows per state (substochastic rows); ``skewed``:
    most states with one row, a few with many."""
    import scipy.sparse as sp

    from mcadas.engine.system import System
    cnt = rng.integers(1, max_choices + 1, size=m)
    if skewed:
        cnt = np.where(rng.random(m) < 0.1, cnt, 1)
    R = int(cnt.sum())
    A = sp.random(R, m, density=density, format="csr", random_state=rng)
    A = sp.csr_matrix(A.multiply(1.0 / np.maximum(A.sum(axis=1), 1.0)))
    b = rng.random(R) * 0.5
    gs = np.concatenate([[0], np.cumsum(cnt)])
    return System(A, b, gs, np.arange(m), np.arange(R), np.ones(R, bool), np.ones(R),
                  np.zeros(R))


@pytest.mark.parametrize("max_choices, skewed", [(1, False), (2, False), (5, False),
                                                 (14, False), (6, True)])
def test_bellman_operator_matches_a_row_by_row_min_and_max(max_choices, skewed):
    """The choice-major iteration kernel (dense padded blocks for common choice indices,
    gathers for rare ones) gives, per state, the min/max over its rows of ``A x + b``,
    computed here row by row from the dense matrix; an ``m x k`` block gives each column's
    vector result; ``reduce(q(x))`` is the same bit for bit."""
    from mcadas.engine.system import Bellman
    rng = np.random.default_rng(max_choices)
    for m in (1, 3, 40, 300):
        s = _random_system(rng, m, max_choices, 0.2 if m > 3 else 0.7, skewed)
        dense = s.A.toarray()
        x = rng.random(m)
        X = rng.random((m, 3))
        for opt in ("min", "max"):
            bell = Bellman(s, opt)
            pick = max if opt == "max" else min
            want = np.array([pick(float(dense[r] @ x + s.b[r])
                                  for r in range(s.gs[i], s.gs[i + 1])) for i in range(m)])
            got = bell(x)
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
            assert np.array_equal(got, bell.reduce(bell.q(x)))
            block = bell(X)
            assert block.shape == (m, 3)
            for c in range(3):
                assert np.array_equal(block[:, c], bell(X[:, c].copy()))


def test_longest_path_layers_equal_kahns_peeling_on_random_dags():
    """The compiled longest-path layering (Dijkstra with a potential) gives the layers of
    Kahn's peeling, repeated edges included."""
    from mcadas.engine.graph import longest_path_layers, topological_rank
    rng = np.random.default_rng(3)
    for _ in range(60):
        n = int(rng.integers(1, 400))
        e = int(rng.integers(0, 4 * n))
        a, b = rng.integers(0, n, e), rng.integers(0, n, e)
        src, dst = np.maximum(a, b), np.minimum(a, b)     # edges to lower ids: a DAG
        keep = src != dst
        perm = rng.permutation(n)                          # hide the order
        src, dst = perm[src[keep]], perm[dst[keep]]
        rank = topological_rank(n, src, dst)
        assert rank is not None
        want = graph.peel_layers(n, src, dst)
        assert np.array_equal(longest_path_layers(n, src, dst, rank), want)
    # a chain 0 <- 1 <- ... <- 9 and a node with two paths of lengths 1 and 9
    src = np.array(list(range(1, 10)) + [10, 10])
    dst = np.array(list(range(0, 9)) + [0, 9])
    layers = longest_path_layers(11, src, dst, np.arange(11))
    assert layers.tolist() == list(range(10)) + [10]

"""Engine paths meant for large models (long chains, compiled graph passes), checked on small
models whose answers follow by hand."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse as sp

from mcadas.engine import graph, reachability_probabilities
from mcadas.engine.acyclic import acyclic_layers
from mcadas.engine.system import make_system
from mcadas.models import Dtmc


def chain(n, p_fail):
    """States 0..n-1 in a line: i -> i+1 with 1 - p_fail, i -> fail (n) with p_fail;
    n-1 -> goal (n+1); fail and goal absorb.  P(F goal) from 0 = (1 - p_fail)^(n-1)."""
    rows, cols, vals = [], [], []
    for i in range(n - 1):
        rows += [i, i]
        cols += [i + 1, n]
        vals += [1 - p_fail, p_fail]
    rows += [n - 1, n, n + 1]
    cols += [n + 1, n, n + 1]
    vals += [1.0, 1.0, 1.0]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(n + 2, n + 2))
    return Dtmc(P, initial_states=[0])


@pytest.mark.parametrize("n", [10, 300])   # 300 > the frontier loop's layer budget
def test_back_reach_on_a_long_chain_matches_the_hand_answer(n):
    m = chain(n, 0.25)
    goal = np.zeros(m.n_states, bool)
    goal[n + 1] = True
    reach = graph.back_reach(m, goal)
    expected = np.ones(m.n_states, bool)
    expected[n] = False                      # the fail sink cannot reach the goal
    assert np.array_equal(reach, expected)
    # only through the rows of states 150.. (when n = 300): the states before cannot
    allowed = np.zeros(m.n_choices, bool)
    allowed[n // 2:] = True
    allowed[n] = False
    reach = graph.back_reach(m, goal, allowed)
    expected = np.zeros(m.n_states, bool)
    expected[n // 2:n] = True
    expected[n + 1] = True
    assert np.array_equal(reach, expected)


@pytest.mark.parametrize("n", [10, 300])
def test_long_acyclic_chain_is_solved_exactly(n):
    m = chain(n, 0.25)
    goal = np.zeros(m.n_states, bool)
    goal[n + 1] = True
    r = reachability_probabilities(m, goal)
    exact = float(Fraction(3, 4) ** (n - 1))
    assert r.method == "acyclic"
    assert r.values[0] == pytest.approx(exact, rel=1e-12)
    assert r.values[n] == 0.0


def test_topological_rank_orders_every_edge_and_rejects_cycles():
    rng = np.random.default_rng(7)
    for _ in range(50):
        n = int(rng.integers(2, 60))
        perm = rng.permutation(n)
        e = rng.integers(0, n, (3 * n, 2))
        e = e[e[:, 0] < e[:, 1]]
        src, dst = perm[e[:, 0]], perm[e[:, 1]]
        rank = graph.topological_rank(n, src, dst)
        assert rank is not None
        assert (rank[src] > rank[dst]).all()
        if src.size:
            # close one cycle: an edge back from a sink of the first edge to its source
            cyc_src = np.append(src, dst[0])
            cyc_dst = np.append(dst, src[0])
            assert graph.topological_rank(n, cyc_src, cyc_dst) is None


def test_acyclic_layers_refuses_a_two_cycle():
    P = sp.csr_matrix(np.array([[0, .5, .5, 0], [.5, 0, 0, .5], [0, 0, 1, 0], [0, 0, 0, 1.]]))
    m = Dtmc(P, initial_states=[0])
    maybe = np.array([True, True, False, False])
    system = make_system(m, maybe, np.array([0, 0, 0, 1.0]))
    assert acyclic_layers(system) is None
    r = reachability_probabilities(m, np.array([False, False, False, True]))
    # x0 = x1 / 2, x1 = x0 / 2 + 1/2  ->  x1 = 2/3, x0 = 1/3
    assert r.values[0] == pytest.approx(1 / 3, rel=1e-9)
    assert r.values[1] == pytest.approx(2 / 3, rel=1e-9)

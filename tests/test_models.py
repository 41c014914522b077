"""Model objects: validation at construction, builders, derived views."""

import numpy as np
import pytest
import scipy.sparse as sp

from mcadas import Dtmc, Mdp, ModelBuilder, ModelError, RewardModel, Valuations


def test_dtmc_normalises_and_counts():
    m = Dtmc(sp.csr_matrix([[0.5, 0.5], [0.0, 1.0]]), initial_states=[0])
    assert (m.n_states, m.n_choices, m.n_transitions) == (2, 2, 3)
    assert m.labels["init"].tolist() == [True, False]


@pytest.mark.parametrize("matrix, message", [
    ([[0.5, 0.4], [0, 1]], "state 0 sum to 0.9"),
    ([[1.2, -0.2], [0, 1]], "out of [0, 1] in row 0"),
    ([[1, 0], [0, 0]], "state 1 has no outgoing transition"),
])
def test_dtmc_rejects_bad_rows(matrix, message):
    with pytest.raises(ModelError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Dtmc(sp.csr_matrix(np.array(matrix, float)), initial_states=[0])


def test_fix_deadlocks_adds_self_loops_and_counts():
    m = Dtmc(sp.csr_matrix(np.array([[0, 1.0], [0, 0]])), initial_states=[0],
             fix_deadlocks=True)
    assert m.n_fixed_deadlocks == 1
    assert m.transitions[1, 1] == 1.0


def test_row_tolerance_is_configurable():
    P = sp.csr_matrix(np.array([[0.5, 0.49], [0, 1]]))
    with pytest.raises(ModelError):
        Dtmc(P, initial_states=[0])
    m = Dtmc(P, initial_states=[0], row_tolerance=0.1)
    assert m.transitions[0].sum() == pytest.approx(1.0, abs=1e-15)


def test_mdp_empty_group_is_rejected_unless_fixed():
    P = sp.csr_matrix(np.array([[0, 1.0], [0, 1.0]]))
    with pytest.raises(ModelError, match="state 1 has no outgoing"):
        Mdp(P[:1], group_starts=[0, 1, 1], initial_states=[0])
    m = Mdp(P[:1], group_starts=[0, 1, 1], initial_states=[0], fix_deadlocks=True)
    assert m.group_starts.tolist() == [0, 1, 2] and m.n_fixed_deadlocks == 1


def test_label_and_reward_lengths_are_checked():
    P = sp.identity(3, format="csr")
    with pytest.raises(ModelError, match="label 'g' has 2 entries, expected 3"):
        Dtmc(P, initial_states=[0], labels={"g": np.array([True, False])})
    with pytest.raises(ModelError, match="state rewards 'r' have 2 entries"):
        Dtmc(P, initial_states=[0], rewards={"r": RewardModel(state=np.ones(2))})
    with pytest.raises(ModelError, match="out of range"):
        Dtmc(P, initial_states=[5])


def test_builder_mdp_actions_and_induced_dtmc():
    b = ModelBuilder("mdp")
    b.add_choice("s0", {"s0": 1.0}, action="stay")
    b.add_choice("s0", {"g": 0.5, "x": 0.5}, action="go")
    b.add_choice("g", {"g": 1.0})
    b.add_choice("x", {"x": 1.0})
    b.add_label("goal", ["g"])
    m = b.build(initial="s0")
    assert m.n_states == 3 and m.n_choices == 4
    assert list(m.action_labels[:2]) == ["stay", "go"]
    d = m.induced_dtmc([1, 0, 0])
    assert d.transitions[0, b.state("g")] == 0.5
    with pytest.raises(ModelError, match="scheduler picks choice 2 at state 0"):
        m.induced_dtmc([2, 0, 0])


def test_vectorised_constructor_matches_builder():
    m = Mdp.from_arrays(2, row_state=[0, 0, 1], row=[0, 1, 1, 2], col=[0, 0, 1, 1],
                        prob=[1.0, 0.25, 0.75, 1.0], initial_states=[0])
    assert m.group_starts.tolist() == [0, 2, 3]
    with pytest.raises(ModelError, match="sorted by state"):
        Mdp.from_arrays(2, row_state=[1, 0], row=[0, 1], col=[0, 0], prob=[1, 1],
                        initial_states=[0])


def test_submodel_and_networkx():
    v = Valuations(("x",), {"x": np.array([0, 1, 2])})
    m = Dtmc(sp.csr_matrix(np.array([[0, 1.0, 0], [0, 1, 0], [0, 0, 1]])), initial_states=[0],
             valuations=v)
    sub = m.submodel([1, 2], initial_states=[0])
    assert sub.n_states == 2 and sub.valuations["x"].tolist() == [1, 2]
    with pytest.raises(ModelError, match="outside the subset"):
        m.submodel([0, 2])
    g = m.to_networkx()
    assert g.number_of_edges() == 3 and g.nodes[2]["x"] == 2


def test_models_are_read_only():
    m = Dtmc(sp.identity(2, format="csr"), initial_states=[0])
    with pytest.raises(ValueError):
        m.labels["init"][0] = False
    with pytest.raises(Exception):
        m.transitions = None


def test_valuations_store_narrow_integers_and_give_int64():
    """Integer columns are kept in the narrowest type of their values (memory of large
    PRISM builds) but read as int64, so arithmetic on them cannot wrap around."""
    from mcadas.models import Valuations
    v = Valuations(("x", "y", "b", "big"),
                   {"x": np.array([0, 120, 7]), "y": np.array([-300, 5, 40000]),
                    "b": np.array([True, False, True]), "big": np.array([0, 2**40, 1])})
    assert [v.raw(n).dtype for n in v.names] == [np.int8, np.int32, np.bool_, np.int64]
    assert v["x"].dtype == np.int64 and (v["x"] + 100).tolist() == [100, 220, 107]
    assert v["y"].tolist() == [-300, 5, 40000] and v["b"].tolist() == [True, False, True]
    assert v.row(1) == {"x": 120, "y": 5, "b": False, "big": 2**40}
    assert not v["x"].flags.writeable
    assert v.subset(np.array([2, 0]))["y"].tolist() == [40000, -300]


@pytest.mark.parametrize("longest", [2, 8, 9, 40])
def test_row_sums_are_reduceats_bit_for_bit(longest):
    """The validation's row sums (models.model._row_sums) are numpy's own
    ``np.add.reduceat`` bit for bit (the normalisation divides by them), for int32 and
    int64 row pointers, rows of every length up to ``longest``, the last row long or not."""
    from mcadas.models.model import _row_sums
    rng = np.random.default_rng(longest)
    for trial in range(60):
        nnz = rng.integers(1, longest + 1, int(rng.integers(1, 300)))
        if trial % 2:
            nnz[-1] = longest
        ip = np.zeros(nnz.size + 1, np.int64)
        np.cumsum(nnz, out=ip[1:])
        data = rng.random(ip[-1]) * 10.0 ** rng.integers(-9, 2, ip[-1])
        for dt in (np.int32, np.int64):
            want = np.add.reduceat(data, ip[:-1].astype(dt))
            got = _row_sums(data, ip.astype(dt), np.diff(ip.astype(dt)))
            assert np.array_equal(got, want)

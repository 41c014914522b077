"""Native builders of the human DTMC and the ADAS MDP (mcadas.adas.driver / assist).

Expected numbers come from the reference data in /work/shared/reference/cbc_adas (SPEC.md
section 9 and README.md there, and the explicit Storm/PRISM exports in ``explicit/``), never
from this implementation's own output.  Tests that need the reference data are skipped with
a reason when it is absent; the hand-computed tests at the top run everywhere.
"""

from __future__ import annotations

import io
import itertools
from pathlib import Path

import numpy as np
import pytest

from mcadas.adas.assist import InterventionError, Interventions, build_adas_mdp
from mcadas.adas.driver import (ADAS_VARIABLES, HUMAN_VARIABLES, build_human_dtmc,
                                build_human_dtmcs)
from mcadas.adas.scenario import Scenario, ScenarioError
from mcadas.adas.tables import ControlTable, Tables, load_tables

from adas_util import constant_tables

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REF = SHARED / "reference" / "cbc_adas"
needs_ref = pytest.mark.skipif(not REF.is_dir(),
                               reason=f"reference data {REF} not available")


@pytest.fixture(scope="module")
def human_tables():
    if not REF.is_dir():
        pytest.skip(f"reference data {REF} not available")
    return load_tables(REF / "tables" / "human_final")


@pytest.fixture(scope="module")
def adas_tables():
    if not REF.is_dir():
        pytest.skip(f"reference data {REF} not available")
    return load_tables(REF / "tables" / "adas_v5")


# ------------------------------------------------------------------------------------------
# Independent test oracle: exact backward induction for models that are acyclic apart from
# self-loops (SPEC.md section 5.4).  Plain Python, deliberately unrelated to the builder and
# to the (future) engine.  It refuses models with other cycles.
# ------------------------------------------------------------------------------------------
def oracle_reach(model, target, optimum="max"):
    """P(F target) per state (DTMC) or Pmin/Pmax (MDP) by backward induction."""
    P = model.transitions
    gs = model.group_starts.tolist()
    indptr, indices, data = P.indptr.tolist(), P.indices.tolist(), P.data.tolist()
    n = model.n_states
    target = np.asarray(target).tolist()
    succ = [set() for _ in range(n)]
    for s in range(n):
        for r in range(gs[s], gs[s + 1]):
            for k in range(indptr[r], indptr[r + 1]):
                if indices[k] != s:
                    succ[s].add(indices[k])
    preds = [[] for _ in range(n)]
    remaining = [len(x) for x in succ]
    for s in range(n):
        for t in succ[s]:
            preds[t].append(s)
    stack = [s for s in range(n) if remaining[s] == 0]
    order = []
    while stack:
        s = stack.pop()
        order.append(s)
        for p in preds[s]:
            remaining[p] -= 1
            if remaining[p] == 0:
                stack.append(p)
    assert len(order) == n, "oracle needs a model that is acyclic apart from self-loops"
    pick = max if optimum == "max" else min
    x = [0.0] * n
    for s in order:
        if target[s]:
            x[s] = 1.0
            continue
        vals = []
        for r in range(gs[s], gs[s + 1]):
            loop = acc = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                if indices[k] == s:
                    loop += data[k]
                else:
                    acc += data[k] * x[indices[k]]
            vals.append(0.0 if loop >= 1.0 - 1e-15 else acc / (1.0 - loop))
        x[s] = pick(vals)
    return np.array(x)


def initial_value(model, target, optimum="max"):
    return oracle_reach(model, target, optimum)[int(model.initial_states[0])]


# ------------------------------------------------------------------------------------------
# reference explicit files (PRISM explicit format), parsed with a few lines of numpy
# ------------------------------------------------------------------------------------------
def read_sta(path):
    lines = Path(path).read_text().splitlines()
    names = tuple(lines[0].strip("()").split(","))
    body = "\n".join(lines[1:]).replace("false", "0").replace("true", "1")
    body = body.replace(":(", ",").replace(")", "")
    arr = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.int64, ndmin=2)
    assert (arr[:, 0] == np.arange(len(arr))).all()
    return names, arr[:, 1:]


def read_tra(path):
    with open(path) as fh:
        header = fh.readline().split()
    return [int(h) for h in header], np.loadtxt(path, skiprows=1, ndmin=2)


def read_lab(path):
    lines = Path(path).read_text().splitlines()
    decl = dict(item.split("=") for item in lines[0].split())
    names = {int(k): v.strip('"') for k, v in decl.items()}
    masks = {}
    for line in lines[1:]:
        s, ids = line.split(":")
        for i in ids.split():
            masks.setdefault(names[int(i)], []).append(int(s))
    return masks


def valuation_matrix(model):
    val = model.valuations
    return np.stack([val[n].astype(np.int64) for n in val.names], axis=1)


def map_reference_states(model, ref_names, ref_vals):
    """Our state id of every reference state, matched by valuation tuple."""
    assert model.valuations.names == ref_names
    ours = {tuple(row): i for i, row in enumerate(valuation_matrix(model).tolist())}
    assert len(ours) == model.n_states
    missing = [tuple(r) for r in ref_vals.tolist() if tuple(r) not in ours]
    assert not missing, f"{len(missing)} reference states not built, e.g. {missing[0]}"
    return np.array([ours[tuple(r)] for r in ref_vals.tolist()])


# ------------------------------------------------------------------------------------------
# hand-made tables (no reference data needed)
# ------------------------------------------------------------------------------------------
def tiny_tables(*, gains=1, crash=0.0, dx=150, vf=30, dt=6, acc=0, p1=0.0, p2=0.0):
    return constant_tables(gains=gains, crash=crash, dx=dx, vf=vf, dt=dt, acc=acc, p1=p1,
                           p2=p2)


def test_hand_computed_chain_without_lane_changes():
    # P_lC = 0, a = 0: the ego drives at 20 m/s behind a lead car 500 m ahead at 15 m/s.
    # gap = 495 - 5t never drops below 6, x = 20t reaches 500 at t = 25, then the car idles at
    # x = 500 until the horizon t = 30 -> 1 + 2*30 states, one successor each.
    m = build_human_dtmc(Scenario(2, 20, 15, 500), tiny_tables())
    assert (m.n_states, m.n_transitions) == (61, 61)
    val = m.valuations
    assert val.names == HUMAN_VARIABLES
    assert not m.labels["crash"].any()
    end = m.labels["end"]
    assert val["t"][end].min() == 25 and val["t"][end].max() == 30
    assert m.labels["deadlock"].sum() == 1
    dead = int(np.flatnonzero(m.labels["deadlock"])[0])
    assert val.row(dead)["t"] == 30 and val.row(dead)["actrState"] == 1
    assert m.transitions[dead, dead] == 1.0
    assert val.row(0) == {"t": 0, "crashed": False, "actrState": 1, "lC": False, "x": 0,
                          "v": 20, "a": 0, "lane": 1}


def test_hand_computed_lane_change_branches():
    # always decide to change lane (P_lC = 1), lane change crashes with probability 0.25
    m = build_human_dtmc(Scenario(2, 20, 15, 100), tiny_tables(crash=0.25, p1=1.0, p2=0.0))
    val = m.valuations
    # state 0 -> DM state at t=1 -> (prob 1) lC=true -> crash 0.25 / overtaking 0.75
    s1 = m.transitions[0].indices[0]
    assert val.row(s1)["actrState"] == 2
    s2 = m.transitions[s1].indices
    assert len(s2) == 1 and val.row(int(s2[0]))["lC"]
    row = m.transitions[int(s2[0])]
    outcome = {bool(val["crashed"][j]): p for j, p in zip(row.indices, row.data)}
    assert outcome == {True: 0.25, False: 0.75}
    ok = [j for j in row.indices if not val["crashed"][j]][0]
    assert val.row(int(ok)) == {"t": 7, "crashed": False, "actrState": 2, "lC": False,
                                "x": 170, "v": 30, "a": 0, "lane": 2}
    assert initial_value(m, m.labels["crash"]) == pytest.approx(0.25, abs=1e-15)


def test_tiny_mdp_all_intervention_subsets():
    tabs = tiny_tables(gains=3, crash=0.2, acc=1, p1=0.5, p2=0.5)
    sc = Scenario(1, 20, 15, 60)
    sizes = {}
    for combo in itertools.product([False, True], repeat=3):
        iv = Interventions(suggest=combo[0], accel=combo[1], steer=combo[2])
        m = build_adas_mdp(sc, tabs, iv)
        assert m.valuations.names == ADAS_VARIABLES
        sizes[combo] = (m.n_states, m.n_choices)
        if not any(combo):
            assert m.n_choices == m.n_states
            assert set(m.action_labels) <= {"drive", "deadlock"}
    assert len(set(sizes.values())) > 1


def test_steer_needs_three_gain_sets():
    with pytest.raises(InterventionError, match="3 steering gain sets"):
        build_adas_mdp(Scenario(2, 25, 15, 50), tiny_tables(gains=1))
    m = build_adas_mdp(Scenario(2, 25, 15, 50), tiny_tables(gains=1),
                       Interventions(steer=False))
    assert not any(str(a).startswith("steer") for a in m.action_labels)


# ------------------------------------------------------------------------------------------
# scenario and option validation
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, parameter, message", [
    (dict(driver=2, v0=14, v1=15, x1=50), "v0", "v0 must be in 15..34"),
    (dict(driver=2, v0=25, v1=35, x1=50), "v1", "v1 must be in 15..34"),
    (dict(driver=2, v0=25, v1=15, x1=0), "x1", "x1 must be in 1..500"),
    (dict(driver=2, v0=25, v1=15, x1=501), "x1", "x1 must be in 1..500"),
    (dict(driver="reckless", v0=25, v1=15, x1=50), "driver", "unknown driver 'reckless'"),
    (dict(driver=4, v0=25, v1=15, x1=50), "driver", "1 \\(aggressive\\)"),
    (dict(driver=True, v0=25, v1=15, x1=50), "driver", "driver must be"),
    (dict(driver=2, v0=25.5, v1=15, x1=50), "v0", "v0 must be an integer"),
    (dict(driver=2, v0="25", v1=15, x1=50), "v0", "v0 must be an integer"),
    (dict(driver=2, v0=25, v1=15, x1=50, length=0), "length", "length must be a positive"),
    (dict(driver=2, v0=25, v1=15, x1=50, horizon=0), "horizon", "horizon must be"),
])
def test_scenario_rejects_bad_values(kwargs, parameter, message):
    with pytest.raises(ScenarioError, match=message) as err:
        Scenario(**kwargs)
    assert err.value.parameter == parameter
    assert isinstance(err.value, ValueError)


def test_scenario_normalises_and_defaults():
    s = Scenario("Cautious", np.int64(21), 19.0, 68)
    assert (s.driver, s.v0, s.v1, s.x1) == (3, 21, 19, 68)
    assert s.driver_name == "cautious" and s.as_tuple() == (3, 21, 19, 68)
    assert (s.horizon_for("human"), s.horizon_for("adas")) == (30, 35)
    assert Scenario(1, 25, 15, 50, horizon=20).horizon_for("adas") == 20
    assert Scenario("2", 25, 15, 50).driver == 2
    assert Scenario(1, 30, 22, 350, length=400).x1 == 350
    with pytest.raises(Exception):
        s.v0 = 30   # frozen


@pytest.mark.parametrize("kwargs, message", [
    (dict(gamma=1.5), "gamma must be a probability"),
    (dict(a_dec=-4), "a_dec must be an integer in -3..3"),
    (dict(accel_deltas=(0, 0)), "distinct"),
    (dict(accel_deltas=()), "at least one"),
    (dict(accel_deltas=(0.5,)), "integers"),
    (dict(steer="yes"), "steer must be True or False"),
])
def test_interventions_reject_bad_values(kwargs, message):
    with pytest.raises(InterventionError, match=message):
        Interventions(**kwargs)


def test_interventions_helpers():
    iv = Interventions().without("accel", "steer")
    assert (iv.suggest, iv.accel, iv.steer) == (True, False, False)
    assert Interventions.none() == Interventions(False, False, False)
    assert Interventions().action_names[-3:] == ("accel-1", "accel+0", "accel+1")
    with pytest.raises(InterventionError, match="unknown intervention"):
        Interventions().without("brake")


# ------------------------------------------------------------------------------------------
# sizes: SPEC.md section 9 (human column and ADAS column), thesis Ch. 3 tables
# ------------------------------------------------------------------------------------------
HUMAN_SIZES = [
    ((1, 25, 15, 50), 150, 164), ((2, 25, 15, 50), 153, 168), ((3, 25, 15, 50), 153, 168),
    ((1, 34, 18, 78), 106, 119), ((1, 31, 31, 52), 227, 251), ((2, 22, 18, 64), 358, 399),
    ((3, 28, 25, 58), 334, 399), ((1, 24, 24, 84), 278, 316), ((3, 21, 19, 68), 364, 426),
    ((2, 24, 17, 52), 215, 238), ((3, 29, 29, 66), 212, 237), ((2, 25, 17, 44), 153, 168),
    ((2, 31, 20, 40), 85, 94),
    ((3, 21, 30, 20), 305, 333),      # thesis Ch. 3 tab:sta_tra_example
]


@needs_ref
@pytest.mark.parametrize("scenario, states, transitions", HUMAN_SIZES)
def test_human_sizes(human_tables, scenario, states, transitions):
    m = build_human_dtmc(Scenario(*scenario), human_tables)
    assert (m.n_states, m.n_transitions) == (states, transitions)
    assert m.n_fixed_deadlocks == 0      # the builder adds its own self-loops


def test_lane_change_probabilities_rounded_like_the_generator():
    # SPEC section 5.3 C4 / 12 A1: the generator prints p and 1-p with 2 decimals, so a
    # collision probability of 0.004 (old 250-run table) disappears; lc_decimals=None keeps it
    tabs = tiny_tables(crash=0.004, p1=1.0)
    sc = Scenario(2, 20, 15, 100)
    rounded = build_human_dtmc(sc, tabs)
    exact = build_human_dtmc(sc, tabs, lc_decimals=None)
    assert not rounded.labels["crash"].any()
    assert exact.labels["crash"].any()
    assert initial_value(exact, exact.labels["crash"]) == pytest.approx(0.004, abs=1e-15)
    with pytest.raises(ValueError, match="lc_decimals"):
        build_human_dtmc(sc, tabs, lc_decimals=-1)


def _runs_tables(crash, runs, gains=1):
    t = tiny_tables(gains=gains, crash=crash, p1=1.0)
    c = t.control
    return Tables(ControlTable(c.crash, c.dx, c.vf, c.dt, c.gains, runs), t.acc, t.dm)


@pytest.mark.parametrize("k", [170, 278, 1, 399])
def test_lane_change_probabilities_exact_fractions_of_a_400_run_table(k):
    # a 400-run table: Acc? = k/400.  Rounding p and 1-p to 2 decimals gives 0.42 + 0.57 = 0.99
    # for k = 170 and 0.70 + 0.31 = 1.01 for k = 278 (not a distribution); the builder uses
    # the exact fractions k/400 and (400-k)/400 instead
    tabs = _runs_tables(k / 400, 400)
    sc = Scenario(2, 20, 15, 100)
    m = build_human_dtmc(sc, tabs)
    crash = m.labels["crash"]
    T = m.transitions.tocsr()
    lc_rows = [s for s in range(m.n_states) if not crash[s] and crash[T[s].indices].any()]
    assert lc_rows
    for s in lc_rows:
        row = T[s]
        got = {bool(crash[j]): p for j, p in zip(row.indices, row.data)}
        assert got == {True: k / 400, False: (400 - k) / 400}
    assert initial_value(m, crash) == pytest.approx(k / 400, abs=1e-15)
    # the ADAS MDP's steering rows likewise (short road: a small model)
    mdp = build_adas_mdp(Scenario(2, 20, 15, 100, length=120), _runs_tables(k / 400, 400, 3),
                         Interventions(suggest=False, accel=False))
    P = mdp.transitions.tocsr()
    lc = np.flatnonzero(~mdp.labels["crash"][mdp.row_state]
                        & (np.diff(P.indptr) == 2)
                        & (np.add.reduceat(mdp.labels["crash"][P.indices], P.indptr[:-1]) == 1))
    assert lc.size
    got = P[lc].multiply(mdp.labels["crash"][None, :].astype(float)).sum(axis=1)
    assert set(np.asarray(got).ravel().tolist()) == {k / 400}


def test_lane_change_probabilities_of_a_100_run_table_are_the_generators_2_decimals():
    # counts out of 100: k/100 is exactly the 2-decimal number the generator prints
    from mcadas.adas.driver import lc_branch_probabilities

    k = np.arange(101.0)
    c, ok = lc_branch_probabilities(_with_crash(k / 100, 100))
    assert np.array_equal(c.ravel(), np.round(k / 100, 2))
    assert np.array_equal(ok.ravel(), np.round(1 - k / 100, 2))


def _with_crash(values, runs):
    n = values.size
    shape = (n, 1, 1, 1, 1)
    z = np.zeros(shape, np.int64)
    return ControlTable(values.reshape(shape), z, z, z, runs=runs)


@needs_ref
def test_human_thesis_size_1_27_22_66(human_tables):
    assert build_human_dtmc(Scenario(1, 27, 22, 66), human_tables).n_states == 396


@needs_ref
def test_human_end_absorbing_option(human_tables):
    # SPEC section 12 B12: absorbing x = 500 reduces 153 states to 112, same F-crash value
    m = build_human_dtmc(Scenario(2, 25, 15, 50), human_tables, end_absorbing=True)
    assert m.n_states == 112
    assert initial_value(m, m.labels["crash"]) == pytest.approx(0.48879808, abs=1e-7)


ADAS_SIZES = [
    ((1, 25, 15, 50), 53868, 126139, 100972),
    ((2, 25, 15, 50), 53868, 126331, 100972),
    ((3, 25, 15, 50), 53868, 126401, 100972),
    ((1, 34, 18, 78), 12213, 26743, 21459),
    ((1, 31, 31, 52), 103531, 360505, 254029),
    ((2, 22, 18, 64), 401632, 1231288, 856310),
    ((3, 28, 25, 58), 209143, 710168, 493360),
    ((1, 24, 24, 84), 320088, 1055570, 745194),
    ((3, 21, 19, 68), 448145, 1414788, 988296),          # the largest case
    ((2, 24, 17, 52), 225095, 650096, 449448),
    ((3, 29, 29, 66), 153464, 530137, 372976),
    ((2, 25, 17, 44), 63403, 156201, 118827),
    ((2, 31, 20, 40), 22135, 50746, 39607),
    ((1, 21, 19, 70), 446895, 1412669, 987823),
    ((1, 30, 22, 50), 110617, 349302, 238076),
]


@needs_ref
@pytest.mark.parametrize("scenario, states, transitions, choices", ADAS_SIZES)
def test_adas_sizes(adas_tables, scenario, states, transitions, choices):
    m = build_adas_mdp(Scenario(*scenario), adas_tables)
    assert (m.n_states, m.n_transitions, m.n_choices) == (states, transitions, choices)


@needs_ref
def test_adas_l400_size(adas_tables):
    # README: explicit/adas_v5_L400_lane_penalising_1_30_22_50, road length 400 m
    m = build_adas_mdp(Scenario(1, 30, 22, 50, length=400), adas_tables)
    assert (m.n_states, m.n_choices, m.n_transitions) == (27862, 57869, 86098)
    assert initial_value(m, m.labels["crash"], "min") == pytest.approx(0.14441734468692,
                                                                     abs=1e-7)
    assert (m.labels["end"] == (m.valuations["x"] == 400)).all()


# ------------------------------------------------------------------------------------------
# structural equality with the reference explicit exports
# ------------------------------------------------------------------------------------------
def _check_labels(model, folder, ids):
    masks = read_lab(folder / "out.lab")
    for ref_name, ours in (("init", "init"), ("deadlock", "deadlock"), ("crashed", "crash"),
                           ("end", "end")):
        expected = np.zeros(model.n_states, bool)
        expected[ids[np.array(masks.get(ref_name, []), dtype=np.int64)]] = True
        assert (model.labels[ours] == expected).all(), ref_name


@needs_ref
@pytest.mark.parametrize("driver", [1, 2, 3])
def test_human_equals_reference_export(human_tables, driver):
    folder = REF / "explicit" / f"human_final_{driver}_25_15_50"
    names, vals = read_sta(folder / "out.sta")
    (n_ref, nnz_ref), tra = read_tra(folder / "out.tra")
    m = build_human_dtmc(Scenario(driver, 25, 15, 50), human_tables)
    assert (m.n_states, m.n_transitions) == (n_ref, nnz_ref) == (len(vals), len(tra))
    ids = map_reference_states(m, names, vals)
    assert ids[0] == 0 and len(set(ids.tolist())) == m.n_states
    ref = np.column_stack([ids[tra[:, 0].astype(int)], ids[tra[:, 1].astype(int)], tra[:, 2]])
    coo = m.transitions.tocoo()
    ours = np.column_stack([coo.row, coo.col, coo.data])
    ref = ref[np.lexsort((ref[:, 1], ref[:, 0]))]
    ours = ours[np.lexsort((ours[:, 1], ours[:, 0]))]
    assert (ref[:, :2] == ours[:, :2]).all()
    np.testing.assert_allclose(ours[:, 2], ref[:, 2], rtol=0, atol=1e-12)
    _check_labels(m, folder, ids)


def _choice_sets(src, choice, dst, prob):
    """state -> sorted list of choices, each a tuple of (dst, prob) sorted by dst."""
    per_choice = {}
    for s, c, d, p in zip(src.tolist(), choice.tolist(), dst.tolist(), prob.tolist()):
        per_choice.setdefault((s, c), []).append((d, p))
    per_state = {}
    for (s, _), entries in per_choice.items():
        entries.sort()
        per_state.setdefault(s, []).append(entries)
    for s, chs in per_state.items():
        chs.sort(key=lambda e: [(d, round(p, 9)) for d, p in e])
    return per_state


@needs_ref
def test_adas_equals_reference_export(adas_tables):
    folder = REF / "explicit" / "adas_v5_2_25_15_50"
    names, vals = read_sta(folder / "out.sta")
    (n_ref, n_choices, nnz_ref), tra = read_tra(folder / "out.tra")
    m = build_adas_mdp(Scenario(2, 25, 15, 50), adas_tables)
    assert (m.n_states, m.n_choices, m.n_transitions) == (n_ref, n_choices, nnz_ref)
    ids = map_reference_states(m, names, vals)
    assert ids[0] == 0
    ref = _choice_sets(ids[tra[:, 0].astype(int)], tra[:, 1].astype(int),
                       ids[tra[:, 2].astype(int)], tra[:, 3])
    coo = m.transitions.tocoo()
    ours = _choice_sets(m.row_state[coo.row], coo.row, coo.col, coo.data)
    assert ref.keys() == ours.keys()
    for s in ref:
        a, b = ref[s], ours[s]
        assert len(a) == len(b), s
        for ca, cb in zip(a, b):
            assert [d for d, _ in ca] == [d for d, _ in cb], s
            np.testing.assert_allclose([p for _, p in cb], [p for _, p in ca], rtol=0,
                                       atol=1e-12)
    _check_labels(m, folder, ids)


@needs_ref
def test_adas_choice_order_and_action_labels(adas_tables):
    m = build_adas_mdp(Scenario(2, 25, 15, 50), adas_tables)
    val = m.valuations
    # SPEC section 13: at t = 0 the human's a_h is 2, so the three options -1, 0, +1 exist,
    # storing a = 1, 2, 3 in this order
    rows = list(m.choices_of(0))
    assert list(m.action_labels[rows]) == ["accel-1", "accel+0", "accel+1"]
    assert [val["a"][m.transitions[r].indices[0]] for r in rows] == [1, 2, 3]
    labels = set(m.action_labels)
    assert labels == {"drive", "deadlock", "suggest_change_lane", "suggest_decelerate",
                      "suggest_continue", "accel-1", "accel+0", "accel+1", "steer_C1",
                      "steer_C2", "steer_C3"}
    # every 3-choice DM state offers cl, dec, con in this order
    counts = np.diff(m.group_starts)
    dm3 = np.flatnonzero((counts == 3) & (val["actrState"] == 2))
    starts = m.group_starts[dm3]
    assert (m.action_labels[starts] == "suggest_change_lane").all()
    assert (m.action_labels[starts + 1] == "suggest_decelerate").all()
    assert (m.action_labels[starts + 2] == "suggest_continue").all()
    # lane-change states offer k = 1, 2, 3 and record it in k_chosen
    lc = np.flatnonzero(val["lC"] & ~val["crashed"])
    lc = lc[counts[lc] == 3]
    assert lc.size
    for k in range(3):
        r = m.group_starts[lc] + k
        assert (m.action_labels[r] == f"steer_C{k + 1}").all()
        P = m.transitions[r]
        assert (val["k_chosen"][P.indices] == k + 1).all()
    # no state has more than 3 choices (SPEC section 6.4)
    assert counts.max() == 3 and counts.min() == 1


# ------------------------------------------------------------------------------------------
# intervention switches on the real tables
# ------------------------------------------------------------------------------------------
@needs_ref
def test_all_off_equals_human_semantics(adas_tables):
    # with no intervention the MDP is the human chain with horizon 35 and absorbing x = 500
    sc = Scenario(2, 25, 15, 50)
    mdp = build_adas_mdp(sc, adas_tables, Interventions.none())
    assert mdp.n_choices == mdp.n_states
    human_tabs = Tables(adas_tables.control.human(), adas_tables.acc, adas_tables.dm)
    dtmc = build_human_dtmc(Scenario(2, 25, 15, 50, horizon=35), human_tabs,
                            end_absorbing=True)
    assert (mdp.n_states, mdp.n_transitions) == (dtmc.n_states, dtmc.n_transitions)
    assert (mdp.valuations["k_chosen"] == 1).all()
    names = HUMAN_VARIABLES
    v_m = np.stack([mdp.valuations[n].astype(np.int64) for n in names], 1)
    v_d = np.stack([dtmc.valuations[n].astype(np.int64) for n in names], 1)
    assert (v_m == v_d).all()
    assert (mdp.transitions != dtmc.transitions).nnz == 0


@needs_ref
@pytest.mark.parametrize("combo", list(itertools.product([False, True], repeat=3)))
def test_every_intervention_subset_builds(adas_tables, combo):
    suggest, accel, steer = combo
    m = build_adas_mdp(Scenario(1, 34, 18, 78), adas_tables,
                       Interventions(suggest=suggest, accel=accel, steer=steer))
    counts = np.diff(m.group_starts)
    labels = set(m.action_labels)
    assert ("suggest_change_lane" in labels) == suggest
    assert ("accel+0" in labels) == accel
    assert ("steer_C2" in labels) == steer
    if not any(combo):
        assert (counts == 1).all()
    else:
        assert counts.max() >= 2
    assert m.labels["init"][0]


@needs_ref
def test_steer_on_human_table_is_refused(human_tables):
    with pytest.raises(InterventionError, match="has 1"):
        build_adas_mdp(Scenario(2, 25, 15, 50), human_tables)


# ------------------------------------------------------------------------------------------
# values with the independent oracle (README.md tables / reference_values)
# ------------------------------------------------------------------------------------------
@needs_ref
@pytest.mark.parametrize("driver, expected", [(2, 0.48879808), (1, 0.6759496),
                                              (3, 0.35379908)])
def test_human_crash_probability(human_tables, driver, expected):
    m = build_human_dtmc(Scenario(driver, 25, 15, 50), human_tables)
    assert initial_value(m, m.labels["crash"]) == pytest.approx(expected, abs=1e-7)
    assert (m.labels["crash"] == m.labels["crashed"]).all()


@needs_ref
def test_human_thesis_values(human_tables):
    m = build_human_dtmc(Scenario(3, 21, 30, 20), human_tables)
    assert initial_value(m, m.labels["crash"]) == pytest.approx(0.02318309171, abs=1e-7)
    m = build_human_dtmc(Scenario(1, 27, 22, 66), human_tables)
    assert initial_value(m, m.labels["crash"]) == pytest.approx(0.3016544722, abs=1e-7)
    target = (m.valuations["x"] == 500) & (m.valuations["t"] < 19)
    assert initial_value(m, target) == pytest.approx(0.5908056801, abs=1e-7)


@needs_ref
def test_human_liveness_headline(human_tables):
    # README: P(F x=500 & t<21) = 0.317952, 0.48928926, 0.59756156 for types 1, 2, 3
    for driver, expected in ((1, 0.317952), (2, 0.48928926), (3, 0.59756156)):
        m = build_human_dtmc(Scenario(driver, 25, 15, 50), human_tables)
        target = m.labels["end"] & (m.valuations["t"] < 21)
        assert initial_value(m, target) == pytest.approx(expected, abs=1e-7)


@needs_ref
@pytest.mark.parametrize("driver, expected", [(2, 0.241970562), (1, 0.42646896),
                                              (3, 0.13595006808)])
def test_adas_min_crash_probability(adas_tables, driver, expected):
    m = build_adas_mdp(Scenario(driver, 25, 15, 50), adas_tables)
    assert initial_value(m, m.labels["crash"], "min") == pytest.approx(expected, abs=1e-7)


@needs_ref
def test_adas_max_liveness(adas_tables):
    m = build_adas_mdp(Scenario(2, 25, 15, 50), adas_tables)
    target = m.labels["end"] & (m.valuations["t"] < 21)
    assert initial_value(m, target, "max") == pytest.approx(0.75615121, abs=1e-7)
    assert initial_value(m, m.labels["end"], "max") == pytest.approx(0.758029438, abs=1e-7)


@needs_ref
def test_variant3_suggestions_only_on_old_table():
    # README / SPEC section 8: explicit/adas_v3_1_30_22_50 is variant 3 (passive suggestions,
    # gamma = 0.1, horizon 35) built with the old 250-run table, whose lane-change
    # probabilities the generator rounds to 2 decimals (lc_decimals=2, the default)
    from mcadas.adas.tables import load_control_table
    human = load_tables(REF / "tables" / "human_final")
    old = Tables(load_control_table(REF / "tables" / "human_old_250runs" / "control_table.csv"),
                 human.acc, human.dm)
    m = build_adas_mdp(Scenario(1, 30, 22, 50), old, Interventions(accel=False, steer=False))
    assert (m.n_states, m.n_choices, m.n_transitions) == (9667, 14159, 23130)
    assert initial_value(m, m.labels["crash"], "min") == pytest.approx(0.2942112825, abs=1e-7)
    target = m.labels["end"] & (m.valuations["t"] < 19)
    assert initial_value(m, target, "max") == pytest.approx(0.694892490, abs=1e-7)
    # the reference valuations (without k_chosen) are exactly ours
    names, vals = read_sta(REF / "explicit" / "adas_v3_1_30_22_50" / "out.sta")
    ours = np.stack([m.valuations[n].astype(np.int64) for n in names], axis=1)
    assert {tuple(r) for r in ours.tolist()} == {tuple(r) for r in vals.tolist()}


@pytest.mark.parametrize("change, message", [
    ({"vf": 40}, "v = 40, outside 15..34"),       # the lane change's final speed
    ({"dx": -400}, "x = -"),                      # a lane change moving backwards
    ({"dt": -50}, "t = -"),
    ({"acc": 5}, "a = 5, outside -3..3"),          # the human's acceleration choice
    ({"crash": 1.0, "vf": 40}, None),              # never taken: the no-crash branch is gone
])
def test_a_successor_outside_the_domain_is_a_one_line_model_error(change, message):
    from mcadas.errors import ModelError

    kw = dict(gains=3, crash=0.2, dx=150, vf=30, dt=6, acc=0, p1=0.5, p2=0.5)
    tables = constant_tables(**{**kw, **change})
    sc = Scenario("average", 30, 20, 40)
    if message is None:
        assert build_human_dtmc(sc, tables).n_states > 1
        return
    with pytest.raises(ModelError, match=message) as e:
        build_human_dtmc(sc, tables)
    assert "inconsistent lookup tables?" in str(e.value) and "\n" not in str(e.value)


def _arrays(m):
    P = m.transitions
    return ([P.data, P.indices, P.indptr, m.initial_states]
            + [m.labels[k] for k in sorted(m.labels)]
            + [np.asarray(m.valuations[k]) for k in m.valuations.names])


def _same_model(a, b) -> bool:
    return all(x.dtype == y.dtype and np.array_equal(x, y)
               for x, y in zip(_arrays(a), _arrays(b), strict=True))


def test_batched_human_chains_are_the_single_builds():
    """One exploration of many scenarios gives each scenario's own chain, array for array
    (tiny tables: no reference data needed); scenarios of other horizons or road lengths
    are explored in their own group, in the order given."""
    tables = constant_tables(gains=1, crash=0.2, dx=150, vf=30, dt=6, acc=0, p1=0.5,
                             p2=0.5)
    scen = [Scenario(d, v0, v1, x1) for d, v0, v1, x1 in
            [(1, 30, 20, 40), (2, 25, 15, 50), (3, 34, 15, 68), (2, 20, 19, 12)]]
    scen += [Scenario(2, 25, 15, 50, horizon=12), Scenario(1, 30, 20, 40, length=300)]
    batched = build_human_dtmcs(scen, tables)
    assert len(batched) == len(scen)
    for s, m in zip(scen, batched):
        assert _same_model(m, build_human_dtmc(s, tables)), s
    assert _same_model(build_human_dtmcs(scen[1:2], tables)[0], batched[1])
    assert build_human_dtmcs([], tables) == []
    with pytest.raises(TypeError, match="Scenario"):
        build_human_dtmcs([(1, 30, 20, 40)], tables)


@needs_ref
def test_batched_human_chains_on_the_published_tables(human_tables):
    scen = [Scenario(d, v0, v1, x1) for d in (1, 2, 3)
            for v0, v1, x1 in ((25, 15, 50), (30, 20, 60), (20, 15, 40), (34, 15, 68))]
    for s, m in zip(scen, build_human_dtmcs(scen, human_tables)):
        assert _same_model(m, build_human_dtmc(s, human_tables)), s
    # the published size of the headline chain
    assert build_human_dtmcs(scen[4:5], human_tables)[0].n_states == 153


def _hint_holds(model) -> bool:
    """The builder's layering hint strictly decreases along every transition but a
    self-loop (checked here entry by entry on the model's own matrix)."""
    from mcadas.models.model import LAYER_HINT

    h = model.__dict__[LAYER_HINT]
    P = model.transitions.tocoo()
    src = model.row_state[P.row]
    off = src != P.col
    return h.shape == (model.n_states,) and bool((h[src[off]] > h[P.col[off]]).all())


@needs_ref
@pytest.mark.parametrize("driver", [1, 2, 3])
def test_builders_leave_a_valid_layer_hint(human_tables, adas_tables, driver):
    """The time-based layering the builders hand to the acyclic pass holds on the human
    chain and the ADAS MDP, and checking with it gives the same bits as without it."""
    from mcadas import api
    from mcadas.models.model import LAYER_HINT

    s = Scenario(driver, 25, 15, 50)
    h = build_human_dtmc(s, human_tables)
    a = build_adas_mdp(s, adas_tables)
    assert _hint_holds(h) and _hint_holds(a)
    props = ["Pmin=? [F crash]", "Pmax=? [F x=500 & t<20]", "Pmax=? [F x=500 & t<25]"]
    with_hint = api.check_many(a, props)
    bare = build_adas_mdp(s, adas_tables)
    del bare.__dict__[LAYER_HINT]
    for r, q in zip(with_hint, api.check_many(bare, props)):
        assert np.array_equal(r.values, q.values) and r.accuracy == q.accuracy

"""Verification, synthesis, policies and simulation of the driver-assistance models.

Expected values come from the reference data (``reference/cbc_adas/README.md`` and SPEC.md
sections 7, 9 and 13); tests that need it skip when ``../shared`` is absent.
"""

import csv
import io

import numpy as np
import pytest

import mcadas
from mcadas.adas import Interventions, Scenario, Tables, get_tables, load_tables
from mcadas.adas.policy import Policy, intervention_kind
from mcadas.adas.properties import for_human, property_text
from mcadas.adas.simulate import pick_run, sample_runs
from mcadas.adas.synthesis import (HEADLINE, PUBLISHED, case_study_1, synthesize, verify)
from mcadas.adas.tables import AccTable, ControlTable, DmTable
from mcadas.errors import UnsupportedError, UserError
from mcadas.models.model import Dtmc, Mdp

TABLES = "reference/cbc_adas/tables"


@pytest.fixture(scope="module")
def adas_v5(shared_dir):
    return load_tables(shared_dir / TABLES / "adas_v5")


@pytest.fixture(scope="module")
def human_final(shared_dir):
    return load_tables(shared_dir / TABLES / "human_final")


@pytest.fixture(scope="module")
def headline(adas_v5, human_final):
    return synthesize(HEADLINE, adas_v5, human_tables=human_final)


def toy_tables(crash_c1=0.5, crash_c23=0.05):
    shape = (2, 3, 43, 20, 20)
    crash = np.full(shape, crash_c1)
    crash[:, 1:] = crash_c23
    return Tables(ControlTable(crash, np.full(shape, 150), np.full(shape, 30),
                               np.full(shape, 6)),
                  AccTable(np.ones((80, 20), np.int64)),
                  DmTable(np.full((3, 80, 20), 0.5), np.full((3, 80), 0.5)), source="toy")


# ----------------------------------------------------------------------------- properties
@pytest.mark.parametrize("spec,system,text", [
    ("safety", "human", "P=? [F crash]"),
    ("safety", "adas", "Pmin=? [F crash]"),
    ("liveness:21", "adas", "Pmax=? [F x=500 & t<21]"),
    ("liveness", "adas", "Pmax=? [F x=500 & t<21]"),
    ("liveness:19", "human", "P=? [F x=500 & t<19]"),
    ("paper-liveness:21", "adas", "Pmax=? [!crash U (x=500 & t<=21)]"),
    ("conditional-liveness:24", "human", "P=? [F (x=500 & t<24) || F x=500]"),
    ("completeness", "human", "P=? [F crash | x=500 | t=30]"),
    ("completeness", "adas", "Pmax=? [F x=500]"),
    ("Pmin=? [F crash]", "adas", "Pmin=? [F crash]"),
])
def test_named_properties(spec, system, text):
    assert property_text(spec, system=system) == text
    mcadas.pctl.parse_property(text)  # every produced text parses


@pytest.mark.parametrize("spec", ["livenes:21", "liveness:x", "liveness:0", "safety:3",
                                  "liveness-safest:0"])
def test_bad_named_properties(spec):
    with pytest.raises(UserError):
        property_text(spec, system="adas")


def test_for_human_strips_optimisation():
    assert str(for_human("Pmin=? [F crash]")) == "P=? [F crash]"
    assert str(for_human("Pmax=? [F x=500 & t<21]")) == "P=? [F x = 500 & t < 21]"


# ----------------------------------------------------------------------------- verify
@pytest.mark.parametrize("scenario,prop,states,transitions,value", [
    (("average", 25, 15, 50), "P=? [F crash]", 153, 168, 0.48879808),
    (("aggressive", 25, 15, 50), "safety", 150, 164, 0.6759496),
    (("cautious", 25, 15, 50), "P=? [F crash]", 153, 168, 0.35379908),
    (("average", 25, 15, 50), "liveness:21", 153, 168, 0.48928926),
    (("cautious", 21, 30, 20), "P=? [F crash]", 305, 333, 0.02318309171),
    (("aggressive", 27, 22, 66), "P=? [F crash]", 396, None, 0.3016544722),
    (("aggressive", 27, 22, 66), "P=? [F x=500 & t<19]", 396, None, 0.5908056801),
])
def test_verify_reference_values(human_final, scenario, prop, states, transitions, value):
    r = verify(Scenario(*scenario), human_final, prop)
    assert r.states == states
    if transitions is not None:
        assert r.transitions == transitions
    assert r.value == pytest.approx(value, abs=1e-8)
    assert r.result.accuracy == "exact"
    d = r.to_json()
    assert {"value", "states", "transitions", "property", "time_s", "accuracy", "lower",
            "upper"} <= set(d)


def test_verify_accepts_pmin(human_final):
    r = verify(HEADLINE, human_final, "Pmin=? [F crash]")
    assert r.property == "P=? [F crash]"
    assert r.value == pytest.approx(0.48879808, abs=1e-8)


def test_verify_conditional_liveness(human_final):
    # thesis Ch. 3: (1,27,22,66) conditional liveness at T=19 = 0.8460 (SPEC 13)
    r = verify(Scenario("aggressive", 27, 22, 66), human_final, "conditional-liveness:19")
    assert r.value == pytest.approx(0.8460, abs=5e-5)


# ----------------------------------------------------------------------------- synthesize
def test_headline_synthesis(headline):
    r = headline
    assert (r.states, r.transitions, r.choices) == (53868, 126331, 100972)
    assert r.value == pytest.approx(0.241970562, abs=1e-7)
    assert r.human_value == pytest.approx(0.48879808, abs=1e-8)
    assert (r.human_model.n_states, r.human_model.n_transitions) == (153, 168)
    assert r.recheck() == pytest.approx(r.value, abs=1e-9)
    d = r.to_json()
    assert {"value", "human_value", "states", "transitions", "choices", "time_s", "accuracy",
            "human_states", "build_s", "solve_s", "policy"} <= set(d)


def test_human_value_defaults_to_c1_rows(adas_v5):
    r = synthesize(HEADLINE, adas_v5, "safety")
    c1 = verify(HEADLINE, Tables(adas_v5.control.human(), adas_v5.acc, adas_v5.dm))
    assert r.human_value == pytest.approx(c1.value, abs=1e-12)
    assert r.human_tables == r.tables


@pytest.mark.parametrize("driver,value", [("aggressive", 0.42646896),
                                          ("cautious", 0.13595006808)])
def test_other_drivers(adas_v5, driver, value):
    r = synthesize(Scenario(driver, 25, 15, 50), adas_v5, human=False)
    assert r.value == pytest.approx(value, abs=1e-7)
    assert r.human_value is None
    induced = mcadas.check(r.model.induced_dtmc(r.policy.scheduler), "P=? [F crash]")
    assert induced.value == pytest.approx(r.value, abs=1e-9)


def test_liveness_synthesis(adas_v5):
    r = synthesize(HEADLINE, adas_v5, "liveness:21", human=False)
    assert r.property == "Pmax=? [F x = 500 & t < 21]"
    assert r.value == pytest.approx(0.75615121, abs=1e-7)
    induced = mcadas.check(r.policy.induced_dtmc(), "P=? [F x=500 & t<21]")
    assert induced.value == pytest.approx(r.value, abs=1e-9)
    t20 = synthesize(HEADLINE, adas_v5, "Pmax=? [F x=500 & t<20]", human=False)
    assert t20.value == pytest.approx(0.600419302, abs=1e-7)


def test_paper_liveness_between_coded_and_completeness(adas_v5):
    # !crash U (x=500 & t<=21) admits t = 21 (t<21 does not) and never more than F x=500
    r = synthesize(HEADLINE, adas_v5, "paper-liveness:21", human=False)
    assert 0.75615121 - 1e-7 <= r.value <= 0.758029438 + 1e-7
    assert r.recheck() == pytest.approx(r.value, abs=1e-9)
    c = synthesize(HEADLINE, adas_v5, "completeness", human=False)
    assert c.value == pytest.approx(0.758029438, abs=1e-7)   # = 1 - Pmin crash


def test_synthesis_refuses_non_optimising_queries(adas_v5):
    for prop in ("P=? [F crash]", "Pmin>=0.5 [F crash]", "R=? [F end]"):
        with pytest.raises(UnsupportedError):
            synthesize(HEADLINE, adas_v5, prop)


def test_interventions_off_equals_human_on_c1(adas_v5):
    r = synthesize(HEADLINE, adas_v5, interventions=Interventions.none(), human=False)
    assert r.choices == r.states
    # end absorbing + horizon 35 do not change F crash (SPEC 12 B.12)
    c1 = verify(HEADLINE, adas_v5)
    assert r.value == pytest.approx(c1.value, abs=1e-9)


def test_toy_synthesis_without_shared_data():
    r = synthesize(HEADLINE, toy_tables())
    assert r.value < r.human_value
    assert r.recheck() == pytest.approx(r.value, abs=1e-12)
    acts = {u["action"] for u in r.policy.usage()}
    assert "steer_C2" in acts   # C2/C3 crash less than the human's own C1 (first in ties)
    assert all(intervention_kind(a) in ("suggest", "accel", "steer") for a in acts)


# ----------------------------------------------------------------------------- policies
def _state(model, reach=None, **vals):
    v = model.valuations
    mask = np.ones(model.n_states, bool) if reach is None else reach.copy()
    for k, x in vals.items():
        mask &= v[k] == x
    return np.flatnonzero(mask)


def test_policy_matches_spec13(headline):
    """SPEC.md section 13: accel-1 at t=0, change lane at t=1, C2/C3 for the lane change at t=2."""
    pol, m = headline.policy, headline.model
    assert pol.action(0) == "accel-1"
    alts = dict(zip(m.action_labels[m.choices_of(0)], pol.choice_values([0])[0]))
    assert alts["accel-1"] == pytest.approx(0.2420, abs=5e-5)
    assert alts["accel+0"] == pytest.approx(0.2560, abs=5e-5)
    assert alts["accel+1"] == pytest.approx(0.2759, abs=5e-5)
    dm1 = _state(m, pol.reachable(), t=1, actrState=2, lane=1)
    assert dm1.size == 1 and pol.action(int(dm1[0])) == "suggest_change_lane"
    cv = dict(zip(m.action_labels[m.choices_of(int(dm1[0]))], pol.choice_values(dm1)[0]))
    assert cv["suggest_decelerate"] == pytest.approx(0.2796, abs=5e-5)
    assert cv["suggest_continue"] == pytest.approx(0.2853, abs=5e-5)
    lc = _state(m, pol.reachable(), t=2, actrState=1, lC=True, x=50, v=26, lane=1)
    assert lc.size == 1
    assert pol.action(int(lc[0])) in ("steer_C2", "steer_C3")
    steer = pol.choice_values(lc)[0]
    assert steer == pytest.approx([0.49, 0.01, 0.01], abs=1e-9)
    # not complied at t=1 -> change lane suggested again at t=2
    dm2 = _state(m, pol.reachable(), t=2, actrState=2, lane=1, x=50, crashed=False)
    assert dm2.size == 1 and all(pol.action(int(s)) == "suggest_change_lane" for s in dm2)


def test_policy_table_and_csv(headline, tmp_path):
    pol = headline.policy
    rows = pol.rows_as_dicts()
    ds = pol.decision_states()
    assert len(rows) == ds.size > 0
    assert [r["state"] for r in rows] == ds.tolist()
    assert np.all(np.diff(pol.model.group_starts)[ds] > 1)
    assert pol.reachable()[ds].all()
    path = tmp_path / "policy.csv"
    text = pol.to_csv(path)
    assert path.read_text() == text
    assert not [p for p in tmp_path.iterdir() if p.name != "policy.csv"]  # no temp file left
    got = list(csv.DictReader(io.StringIO(text)))
    assert list(got[0]) == ["state", "t", "crashed", "actrState", "lC", "x", "v", "a",
                            "k_chosen", "lane", "action", "value", "visits", "alternatives"]
    assert got[0]["state"] == "0" and got[0]["action"] == "accel-1"
    assert float(got[0]["value"]) == pytest.approx(0.241970562, abs=1e-9)
    assert got[0]["alternatives"].split(";")[0].startswith("accel-1=0.24197")


def test_expected_visits_match_forward_distribution(headline):
    """Visits from the linear solve equal the summed step distributions (acyclic chain)."""
    pol = headline.policy
    y = pol.expected_visits()
    P = pol.induced_dtmc().transitions
    absorbing = np.isclose(P.diagonal(), 1.0)
    dist = np.zeros(P.shape[0])
    dist[0] = 1.0
    total = np.zeros_like(dist)
    for _ in range(200):
        total += dist
        dist = P.T @ np.where(absorbing, 0.0, dist)
    transient = ~absorbing
    assert np.allclose(y[transient], total[transient], atol=1e-12)
    assert y[0] == pytest.approx(1.0)
    usage = pol.usage()
    assert sum(u["expected_uses"] for u in usage) == pytest.approx(y[pol.decision_states()].sum())
    assert {u["action"] for u in usage} >= {"accel-1", "suggest_change_lane"}
    by = {u["action"]: u for u in usage}
    assert by["accel-1"]["intervenes"] and not by["steer_C1"]["intervenes"]


def test_policy_rejects_step_schedulers():
    m = Mdp.from_arrays(2, [0, 0, 1], [0, 1, 2], [1, 0, 1], [1.0, 1.0, 1.0],
                        initial_states=[0], labels={"goal": [1]})
    r = mcadas.check(m, "Pmax=? [F<=2 goal]", scheduler=True)
    if not isinstance(r.scheduler, mcadas.models.Scheduler):
        with pytest.raises(UserError):
            Policy.from_result(m, r)


# ----------------------------------------------------------------------------- simulation
def test_sampled_crash_rates_agree_with_model(headline):
    n = 20000
    h = sample_runs(headline.human_model, n, seed=3)
    a = sample_runs(headline.model, n, policy=headline.policy, seed=3)
    for runs, value in ((h, headline.human_value), (a, headline.value)):
        st = runs.stats()
        assert st.runs == n and st.truncated == 0
        assert abs(st.crash_rate - value) < 4.5 * np.sqrt(value * (1 - value) / n)
        assert st.mean_time_to_end == pytest.approx(20.0, abs=0.5)  # SPEC 13: x=500 at t~20
    # reached-the-end rate of the ADAS equals 1 - crash (completeness, SPEC 7.1)
    assert a.stats().end_rate == pytest.approx(1 - a.stats().crash_rate, abs=1e-12)


def test_runs_are_seeded_and_valid(headline):
    a1 = sample_runs(headline.model, 50, policy=headline.policy, seed=7)
    a2 = sample_runs(headline.model, 50, policy=headline.policy, seed=7)
    assert np.array_equal(a1.states, a2.states)
    P = a1.model.transitions
    for i in range(50):
        tr = a1.trajectory(i)
        s = tr["state"]
        assert s[0] == 0
        assert all(P[u, v] > 0 for u, v in zip(s[:-1], s[1:]))     # every step is possible
        assert np.all(np.diff(tr["t"]) >= 0)
    assert np.all(a1.values("x") >= 0)
    assert pick_run(a1, crashed=True) == int(np.flatnonzero(a1.crashed)[0]) \
        if a1.crashed.any() else True


def test_sample_runs_errors():
    m = Mdp.from_arrays(1, [0, 0], [0, 1], [0, 0], [1.0, 1.0], initial_states=[0])
    with pytest.raises(UserError):
        sample_runs(m, 10)
    d = Dtmc.from_arrays(1, [0], [0], [1.0], initial_states=[0])
    with pytest.raises(UserError):
        sample_runs(d, 0)
    r = sample_runs(d, 5, seed=0)
    assert r.lengths.tolist() == [0] * 5 and r.states.shape == (5, 1)


def test_sample_runs_cyclic_chain_counts():
    # geometric number of steps: 0 -> 0 w.p. 0.5, -> 1 (absorbing) w.p. 0.5; mean 2 steps
    d = Dtmc.from_arrays(2, [0, 0, 1], [0, 1, 1], [0.5, 0.5, 1.0], initial_states=[0],
                         labels={"crash": [1]})
    r = sample_runs(d, 20000, seed=0)
    assert r.lengths.mean() == pytest.approx(2.0, abs=0.05)
    assert r.crashed.all()


# ----------------------------------------------------------------------------- simulated tables
@pytest.fixture(scope="session")
def simulated_tables(sim_cache):
    """mcadas's own tables (simulated once per session in the shared temporary cache)."""
    return get_tables(cache_dir=sim_cache)


def test_simulated_tables_headline(simulated_tables):
    h = verify(HEADLINE, simulated_tables)
    assert abs(h.value - 0.48879808) <= 0.05
    r = synthesize(HEADLINE, simulated_tables)
    assert r.human_value == pytest.approx(h.value, abs=1e-12)
    assert abs(r.value - 0.241970562) <= 0.05
    assert r.recheck() == pytest.approx(r.value, abs=1e-9)


def test_case_study_1(adas_v5, human_final):
    cs = case_study_1(adas_v5, human_tables=human_final, runs=100, seed=0)
    assert cs.human_value == pytest.approx(0.48879808, abs=1e-8)
    assert cs.adas_value == pytest.approx(0.241970562, abs=1e-7)
    assert cs.published == PUBLISHED
    (c1, h), (c2, a) = cs.example_runs()
    assert h["crashed"][-1] and not a["crashed"][-1]
    assert "Human driver alone" in c1 and "ADAS" in c2

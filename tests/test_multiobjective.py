"""Multi-objective model checking: hand-solved examples, the exact occupation-measure LP
(scipy HiGHS) on random MDPs, every returned scheduler re-checked on its induced chain,
PRISM's published Pareto points of the lane-penalising study, and the CLI."""

import json

import numpy as np
import pytest
from storm_util import random_model

import mcadas
from mcadas.engine import multiobjective as mo
from mcadas.errors import UnsupportedError
from mcadas.models import ModelBuilder


def build(spec, init="s0", rewards=None, labels=None):
    """spec: {state: [(action, {succ: prob}), ...]}; rewards {(state, action): r}."""
    b = ModelBuilder("mdp")
    for s, choices in spec.items():
        for a, dist in choices:
            b.add_choice(s, dist, action=a, reward=(rewards or {}).get((s, a), 0.0))
    for name, states in (labels or {}).items():
        b.add_label(name, [b.state(s) for s in states])
    return b.build(initial=init)


# s0: "a" reaches A, "b" reaches B, "c" splits evenly, "d" goes to the sink X
SPLIT = {"s0": [("a", {"A": 1}), ("b", {"B": 1}), ("c", {"A": .5, "B": .5}), ("d", {"X": 1})],
         "A": [("stay", {"A": 1})], "B": [("stay", {"B": 1})], "X": [("stay", {"X": 1})]}


@pytest.fixture(scope="module")
def split():
    return build(SPLIT, labels={"A": ["A"], "B": ["B"], "X": ["X"]})


def test_hand_pareto_segment(split):
    # by hand: the achievable set is the triangle below the segment (1,0)-(0,1)
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], Pmax=? [F "B"])', precision=1e-6)
    assert r.pareto.shape == (2, 2)
    assert np.allclose(r.pareto, [[0, 1], [1, 0]], atol=1e-12)
    assert r.error <= 1e-6
    # the outer approximation lies on/above the segment and within the error of it
    assert (r.outer.sum(axis=1) >= 1 - 1e-9).all()
    assert (r.outer.sum(axis=1) <= 1 + 2 * r.error + 1e-9).all()
    # each vertex's scheduler reproduces it on the induced chain
    for pt, s in zip(r.pareto, r.schedulers):
        d = split.induced_dtmc(s)
        assert mcadas.check(d, 'P=? [F "A"]').value == pytest.approx(pt[0], abs=1e-12)
        assert mcadas.check(d, 'P=? [F "B"]').value == pytest.approx(pt[1], abs=1e-12)


def test_hand_min_and_max(split):
    # max A and min B at once: "a" does both (a single Pareto point)
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], Pmin=? [F "B"])')
    assert np.allclose(r.pareto, [[1, 0]])
    # min A and min B: the sink choice d gives (0, 0)
    r = mcadas.check(split, 'multi(Pmin=? [F "A"], Pmin=? [F "B"])')
    assert np.allclose(r.pareto, [[0, 0]])


def test_hand_numerical_and_mixture(split):
    # max P(F A) subject to P(F B) >= 0.3: 0.7, by hand (mass 1 split between A and B)
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], P>=0.3 [F "B"])', scheduler=True)
    assert r.value == pytest.approx(0.7, abs=1e-9)
    assert r.value_lower <= 0.7 + 1e-12 and r.value_upper >= 0.7 - 1e-12
    mix = r.scheduler
    assert isinstance(mix, mo.MixtureScheduler)
    work = r.multi.work
    vals = mo.evaluate_objectives(work, mix)
    assert vals[0] == pytest.approx(0.7, abs=1e-9) and vals[1] >= 0.3 - 1e-9
    # the randomised memoryless form plays a with 0.7 and b with 0.3 (or c/a/b mixes that
    # give the same point); re-checked on its own induced chain
    rz = mo.mixture_to_randomized(work, mix)
    assert rz is not None
    assert np.allclose(mo.evaluate_objectives(work, rz), vals, atol=1e-12)
    # the exact LP agrees
    val, lp_sched = mo.lp_optimum(work, 0, [-np.inf, 0.3])
    assert val == pytest.approx(0.7, abs=1e-9)
    assert np.allclose(mo.evaluate_objectives(work, lp_sched), [0.7, 0.3], atol=1e-9)


def test_hand_achievability_and_infeasible(split):
    assert mcadas.check(split, 'multi(P>=0.7 [F "A"], P>=0.3 [F "B"])').value is True
    assert mcadas.check(split, 'multi(P>=0.7 [F "A"], P>=0.31 [F "B"])').value is False
    assert mcadas.check(split, 'multi(P>=0.5 [F "A"], P<=0.2 [F "B"])').value is True
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], P>=0.7 [F "B"], P>=0.4 [F "X"])')
    assert r.value == "infeasible"
    assert r.to_json()["value"] == "infeasible"


def _now_or_wait():
    """s0 -> (wait) s1 -> (go) G needs 2 steps; "now" reaches H at once."""
    return build({"s0": [("now", {"H": 1}), ("wait", {"s1": 1})],
                  "s1": [("go", {"G": 1}), ("back", {"s0": 1})],
                  "G": [("g", {"G": 1})], "H": [("h", {"H": 1})]},
                 labels={"G": ["G"], "H": ["H"]})


def _wait_loop():
    """s0 -> s1, where "go" reaches G and "back" (reward 1) returns to s0."""
    return build({"s0": [("wait", {"s1": 1})],
                  "s1": [("go", {"G": 1}), ("back", {"s0": 1})],
                  "G": [("g", {"G": 1})]}, rewards={("s1", "back"): 1.0},
                 labels={"G": ["G"]})


def test_step_bounded_objectives_need_step_dependent_schedulers():
    # s0 -> (wait) s1 -> (go) G needs 2 steps; "now" reaches H at once.  F<=1 H vs F G:
    # Pareto points (1, 0) [now] and (0, 1) [wait]; with F<=2 G also fine.  Step-bounded
    # objectives run on the product with a step counter.
    m = _now_or_wait()
    r = mcadas.check(m, 'multi(Pmax=? [F<=1 "H"], Pmax=? [F<=2 "G"])')
    assert np.allclose(r.pareto, [[0, 1], [1, 0]], atol=1e-12)
    # with 1 step G is unreachable: the front collapses to (1, 0)
    r = mcadas.check(m, 'multi(Pmax=? [F<=1 "H"], Pmax=? [F<=1 "G"])')
    assert np.allclose(r.pareto, [[1, 0]])
    assert r.multi.work.memory_of is not None
    # cumulative reward C<=3 of the "back" loop (reward 1) vs reaching G within 3 steps
    m2 = _wait_loop()
    r = mcadas.check(m2, 'multi(Rmax=? [C<=4], Pmax=? [F<=4 "G"])')
    # by hand: back at step 1 and go at step 3 -> reward 1 and G at step 4 (1, 1);
    # back twice -> reward 2 and no G within 4 steps: (2, 0)
    assert np.allclose(r.pareto, [[1, 1], [2, 0]], atol=1e-12)
    for pt, s in zip(r.pareto, r.schedulers):
        assert np.allclose(mo.evaluate_objectives(r.multi.work, s), pt, atol=1e-12)


def test_products_too_large_for_a_dense_index_use_sorted_keys(monkeypatch):
    # the same hand-solved step-bounded fronts as above, with the product's state index
    # forced onto its sorted-array form (used when the key space exceeds the dense limit)
    monkeypatch.setattr(mo, "_DENSE_INDEX_LIMIT", 0)
    m = _now_or_wait()
    r = mcadas.check(m, 'multi(Pmax=? [F<=1 "H"], Pmax=? [F<=2 "G"])')
    assert np.allclose(r.pareto, [[0, 1], [1, 0]], atol=1e-12)
    m2 = _wait_loop()
    r = mcadas.check(m2, 'multi(Rmax=? [C<=4], Pmax=? [F<=4 "G"])')
    assert np.allclose(r.pareto, [[1, 1], [2, 0]], atol=1e-12)
    # a random model whose front needs the undecided bits and the step counter
    m3 = _random(3)
    query = 'multi(Pmax=? [F<=3 "goal"], Pmax=? [F "b"])'
    sorted_front = mcadas.check(m3, query, precision=1e-6)
    assert sorted_front.multi.work.mdp.n_states > m3.n_states
    monkeypatch.setattr(mo, "_DENSE_INDEX_LIMIT", 60_000_000)
    dense_front = mcadas.check(m3, query, precision=1e-6)
    assert np.array_equal(sorted_front.pareto, dense_front.pareto)


def test_rmax_infinite_is_refused_and_rmin_infinite_choices_dropped():
    m = build({"s0": [("loop", {"s0": 1}), ("out", {"G": 1})], "G": [("g", {"G": 1})]},
              rewards={("s0", "loop"): 1.0}, labels={"G": ["G"]})
    with pytest.raises(UnsupportedError, match=r"Rmax=\? \[C\].*infinite"):
        mcadas.check(m, 'multi(Rmax=? [C], Pmax=? [F "G"])')
    # minimising: staying forever costs infinity, so only "out" is Pareto optimal
    r = mcadas.check(m, 'multi(Rmin=? [C], Pmin=? [F "G"])')
    assert np.allclose(r.pareto, [[0, 1]])


def test_neutral_end_component_is_not_a_trap():
    # s0 <-> s1 with no reward is a neutral end component; leaving it reaches G (0.5) or
    # B (0.5) from s1, or G surely from s0 at cost 1.  Max P(F G) = 1 needs to leave.
    m = build({"s0": [("to1", {"s1": 1}), ("exit", {"G": 1})],
               "s1": [("to0", {"s0": 1}), ("gamble", {"G": .5, "B": .5})],
               "G": [("g", {"G": 1})], "B": [("b", {"B": 1})]},
              rewards={("s0", "exit"): 1.0}, labels={"G": ["G"], "B": ["B"]})
    r = mcadas.check(m, 'multi(Pmax=? [F "G"], Rmin=? [C])')
    # by hand: (1, 1) via exit, (0.5, 0) via gamble; staying forever gives (0, 0), dominated
    assert np.allclose(r.pareto, [[0.5, 0], [1, 1]], atol=1e-12)
    for pt, s in zip(r.pareto, r.schedulers):
        d = m.induced_dtmc(s)
        assert mcadas.check(d, 'P=? [F "G"]').value == pytest.approx(pt[0], abs=1e-12)
        assert mcadas.check(d, 'R=? [C]').value == pytest.approx(pt[1], abs=1e-12)


def test_dtmc_objectives_are_evaluated():
    b = ModelBuilder("dtmc")
    for s, t, p in [(0, 1, .25), (0, 2, .75), (1, 1, 1), (2, 2, 1)]:
        b.add_transition(s, t, p)
    b.add_label("one", [1])
    b.add_label("two", [2])
    d = b.build()
    r = mcadas.check(d, 'multi(P=? [F "one"], P=? [F "two"])')
    assert np.allclose(r.pareto, [[0.25, 0.75]])
    assert mcadas.check(d, 'multi(P>=0.25 [F "one"], P<=0.75 [F "two"])').value is True
    assert mcadas.check(d, 'multi(P>=0.3 [F "one"])').value is False


# ----------------------------------------------------------------------------- random MDPs
QUERIES = ['multi(Pmax=? [F "goal"], Pmin=? [F "b"])',
           'multi(Pmax=? [F "goal"], Pmax=? [F "b"])',
           'multi(Pmax=? ["a" U "goal"], Pmax=? [F "b"], Pmin=? [F "goal"])',
           'multi(Pmax=? [F<=3 "goal"], Pmax=? [F "b"])']


def _random(seed):
    return random_model(seed, "mdp", n_range=(4, 18)).model


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("query", QUERIES)
def test_random_fronts_against_exact_lp(seed, query):
    m = _random(seed)
    eps = 1e-4
    r = mcadas.check(m, query, precision=eps)
    res = r.multi
    work = res.work
    k = work.k
    rng = np.random.default_rng(seed)
    Y = r.pareto * work.sign
    for _ in range(6):
        w = rng.random(k) + 1e-3
        exact = mo.lp_weighted(work, w)          # max over all schedulers (LP, exact)
        inner = float((Y @ w).max())
        assert inner <= exact + 1e-9             # vertices are achievable
        # the outer approximation contains the exact optimum in every direction
        assert res.contains_outer(mo.lp_point(work, w), tol=1e-9)
        assert exact - inner <= (r.error + 1e-9) * w.sum()
    for pt, s in zip(r.pareto, r.schedulers):
        assert np.allclose(mo.evaluate_objectives(work, s), pt, atol=1e-9)
        assert res.contains_outer(pt)
    # a point between two vertices: a mixture of their schedulers achieves it
    if len(r.pareto) >= 2:
        mid = (r.pareto[0] + r.pareto[1]) / 2
        mix = res.achieve(mid)
        got = mo.evaluate_objectives(work, mix)
        assert (work.sign * got >= work.sign * mid - 1e-9).all()
        far = r.pareto.max(axis=0) * (work.sign > 0) + r.pareto.min(axis=0) * (work.sign < 0)
        if res.inner_distance(far) > 1e-6:
            assert res.achieve(far) is None


@pytest.mark.parametrize("seed", range(8))
def test_random_weighted_sums_exact(seed):
    m = _random(seed)
    r = mcadas.check(m, QUERIES[0])
    work = r.multi.work
    rng = np.random.default_rng(100 + seed)
    for _ in range(5):
        w = rng.random(2) + 1e-3
        point, choice, value = mo.weighted_optimum(work, w)
        wf = mo._floor(w)
        assert value == pytest.approx(mo.lp_weighted(work, wf), abs=1e-9)
        assert np.allclose(mo.evaluate_objectives(work, choice), point, atol=1e-9)


@pytest.mark.parametrize("seed", range(10))
def test_random_numerical_against_exact_lp(seed):
    m = _random(seed)
    rng = np.random.default_rng(seed)
    t = float(np.round(rng.random() * 0.6, 2))
    q = f'multi(Pmax=? [F "goal"], P>={t} [F "b"])'
    r = mcadas.check(m, q, scheduler=True, precision=1e-6)
    work = r.multi.work
    exact, _ = mo.lp_optimum(work, 0, [-np.inf, t])
    if exact == "infeasible":
        assert r.value == "infeasible"
        assert not mo.lp_achievable(work, [-np.inf, t])
        return
    assert r.value_lower - 1e-9 <= exact <= r.value_upper + 1e-9
    assert r.value == pytest.approx(exact, abs=1e-6 + 1e-9)
    vals = mo.evaluate_objectives(work, r.scheduler)
    assert vals[0] == pytest.approx(r.value, abs=1e-9) and vals[1] >= t - 1e-9
    ach = mcadas.check(m, f'multi(P>={exact - 1e-3:.6f} [F "goal"], P>={t} [F "b"])').value
    assert ach is True
    if exact + 1e-3 <= 1:
        assert mcadas.check(m, f'multi(P>={exact + 1e-3:.6f} [F "goal"], '
                               f'P>={t} [F "b"])').value is False


# ----------------------------------------------------------------------------- PRISM
LANE = "reference/cbc_adas/explicit/adas_v5_L400_lane_penalising_1_30_22_50"


@pytest.fixture(scope="module")
def lane(shared_dir_module):
    return mcadas.load_model(shared_dir_module / LANE / "out.tra")


@pytest.fixture(scope="module")
def shared_dir_module():
    from conftest import SHARED
    if not SHARED.is_dir():
        pytest.skip(f"shared reference data not found at {SHARED}")
    return SHARED


def test_lane_penalising_front_contains_prism_points(lane, shared_dir_module):
    text = (shared_dir_module / LANE / "prism_paretopoints_Pmin_crash_vs_Rmin_C.txt").read_text()
    import ast
    prism = np.array(ast.literal_eval(text))
    r = mcadas.check(lane, 'multi(Pmin=? [F crashed], Rmin=? [C])')
    assert r.error <= 1e-4
    res = r.multi
    for p in prism:
        # PRISM's points are achievable: inside our outer approximation, and within our
        # error (plus PRISM's value-iteration error, 1e-6) of our inner one
        assert res.contains_outer(p, tol=1e-6)
        assert res.inner_distance(p) <= r.error + 1e-6
    # the extremes: Pmin [F crashed] (PRISM) and Rmin [C] (Storm: 1.56898139761965)
    assert r.pareto[:, 0].min() == pytest.approx(0.14441734468692008, abs=1e-9)
    assert r.pareto[:, 1].min() == pytest.approx(1.56898139761965, abs=1e-9)
    for pt, s in zip(r.pareto, r.schedulers):
        d = lane.induced_dtmc(s)
        assert mcadas.check(d, "P=? [F crashed]").value == pytest.approx(pt[0], abs=1e-9)
        assert mcadas.check(d, "R=? [C]").value == pytest.approx(pt[1], abs=1e-9)


def test_lane_penalising_policy_for_bound(lane):
    r = mcadas.check(lane, 'multi(Pmin=? [F crashed], R<=1.8 [C])', scheduler=True)
    work = r.multi.work
    exact, _ = mo.lp_optimum(work, 0, [-np.inf, -1.8])
    assert r.value_lower - 1e-9 <= exact <= r.value_upper + 1e-9
    rz = mo.mixture_to_randomized(work, r.scheduler)
    assert rz is not None and not rz.deterministic
    chain = mcadas.models.Dtmc(rz.induced_matrix(lane), initial_states=lane.initial_states,
                               labels=lane.labels,
                               rewards={"": mcadas.models.RewardModel(
                                   state=rz.row_weights(lane) @ mcadas.engine.row_rewards(lane))},
                               valuations=lane.valuations)
    assert mcadas.check(chain, "P=? [F crashed]").value == pytest.approx(r.value, abs=1e-9)
    assert mcadas.check(chain, "R=? [C]").value <= 1.8 + 1e-9


# ----------------------------------------------------------------------------- CLI
def test_cli_json_and_schedulers(tmp_path, split, capsys):
    from mcadas.cli import main
    from mcadas.models.io import save_model
    path = tmp_path / "m.npz"
    save_model(split, path)
    out = tmp_path / "s.json"
    rc = main(["check", str(path), 'multi(Pmax=? [F "A"], Pmax=? [F "B"])',
               'multi(Pmax=? [F "A"], P>=0.3 [F "B"])', "--json", "--scheduler", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    lines = [json.loads(x) for x in cap.out.splitlines()]
    assert np.allclose(lines[0]["pareto"], [[0, 1], [1, 0]])
    assert lines[0]["error"] <= 1e-4 and "outer" in lines[0]
    assert lines[1]["value"] == pytest.approx(0.7, abs=1e-9)
    sch = json.loads(out.read_text())
    assert [e.get("vertex") for e in sch] == [0, 1, None]
    assert sch[0]["kind"] == "memoryless" and sch[2]["kind"] == "mixture"
    assert "memoryless" in sch[2]
    # a bad objective: one line naming it, exit status 2, no traceback
    assert main(["check", str(path), 'multi(P=? [F "A"], Pmax=? [F "B"])']) == 2
    err = capsys.readouterr().err
    assert "Pmin=? or Pmax=?" in err and "Traceback" not in err


# ----------------------------------------------------------------------------- ADAS
@pytest.fixture(scope="module")
def adas_v5(shared_dir_module):
    from mcadas.adas import load_tables
    return load_tables(shared_dir_module / "reference/cbc_adas/tables/adas_v5")


def test_adas_lane_front_equals_prism_export_and_policy(adas_v5, lane):
    from mcadas.adas import Scenario
    from mcadas.adas.tradeoff import lane_front
    tr = lane_front(Scenario(1, 30, 22, 50, length=400), adas_v5)
    # the model mcadas builds has the PRISM export's size, and the same front
    assert tr.model.n_states == lane.n_states
    ref = mcadas.check(lane, 'multi(Pmin=? [F crashed], Rmin=? [C])')
    assert tr.pareto.shape == ref.pareto.shape
    assert np.allclose(tr.pareto, ref.pareto, atol=1e-9)
    pol = tr.policy(bound=1.8)
    # the policy's chain, re-checked objective by objective
    chain = pol.induced_dtmc()
    crash = mcadas.check(chain, 'P=? [F "crash"]').value
    steps = mcadas.check(chain, 'R=? [C]').value
    assert crash == pytest.approx(pol.point[0], abs=1e-9)
    assert steps <= 1.8 + 1e-9
    assert len(pol.randomised_states()) >= 1
    table = pol.table()
    assert table["randomised"].any()
    row = int(np.flatnonzero(table["randomised"])[0])
    probs = [float(x.split("=")[1]) for x in table["distribution"][row].split(";")]
    assert sum(probs) == pytest.approx(1.0) and len(probs) >= 2
    runs = pol.sample_runs(4000, seed=3)
    st = runs.stats()
    assert abs(st.crash_rate - crash) <= 4 * st.crash_se + 1e-3


def test_adas_unsafe_adversary_thesis_value(adas_v5):
    from mcadas.adas import Scenario
    from mcadas.adas.tradeoff import unsafe_front
    tr = unsafe_front(Scenario(1, 30, 22, 50, length=400), adas_v5)
    pol = tr.policy(bound=0.5)
    # thesis: 0.5326
    assert pol.point[0] == pytest.approx(0.5326, abs=5e-5)
    assert pol.point[1] >= 0.5 - 1e-9


def test_cli_adas_pareto(tmp_path, shared_dir_module, capsys):
    from mcadas.cli import main
    tabs = shared_dir_module / "reference/cbc_adas/tables/adas_v5"
    rc = main(["adas", "pareto", "--tables", str(tabs), "--T", "auto", "--json", "--points",
               str(tmp_path / "p.csv"), "--bound", "0.3", "--policy", str(tmp_path / "pol.csv")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    out = json.loads(cap.out)
    # SPEC 7.2: T auto is the smallest T in 16..25 with Pmax > 0.001
    T = out["T"]
    m = mcadas.adas.build_adas_mdp(mcadas.adas.Scenario(2, 25, 15, 50),
                                   mcadas.adas.load_tables(tabs))
    assert mcadas.check(m, f"Pmax=? [F x=500 & t<{T}]").value > 0.001
    assert mcadas.check(m, f"Pmax=? [F x=500 & t<{T - 1}]").value <= 0.001
    P = np.array(out["pareto"])
    assert out["error"] <= 1e-4
    assert P[:, 0].min() == pytest.approx(mcadas.check(m, 'Pmin=? [F "crash"]').value, abs=1e-9)
    cond = np.array(out["conditional"])
    assert np.allclose(cond[:, 1], np.minimum(P[:, 1] / (1 - P[:, 0]), 1))
    assert out["policy"]["point"][1] <= 0.3 + 1e-9
    assert (tmp_path / "p.csv").read_text().startswith("vertex,")
    assert "distribution" in (tmp_path / "pol.csv").read_text().splitlines()[0]
    assert main(["adas", "pareto", "--T", "soon"]) == 2
    assert "--T expects an integer" in capsys.readouterr().err


# ----------------------------------------------------------------------------- Storm
STORM_QUERIES = ['multi(Pmax=? [F "goal"], Pmin=? [F "b"])',
                 'multi(Pmax=? [F "goal"], Pmax=? [F "b"])',
                 'multi(Pmax=? ["a" U "goal"], Pmin=? [F<=4 "b"])',
                 'multi(Pmax=? [F "goal"], Rmin=? [C])']


def _dominated_distance(points, x, sign):
    """Smallest t with sign*x - t dominated by a mixture of ``points`` (max space)."""
    from scipy.optimize import linprog
    Y = np.asarray(points, float) * sign
    y = np.asarray(x, float) * sign
    m, k = Y.shape
    c = np.zeros(m + 1)
    c[-1] = 1
    res = linprog(c, A_ub=np.hstack([-Y.T, -np.ones((k, 1))]), b_ub=-y,
                  A_eq=np.append(np.ones(m), 0)[None, :], b_eq=[1],
                  bounds=[(0, None)] * m + [(None, None)], method="highs")
    return float(res.x[-1])


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("query", STORM_QUERIES)
def test_random_fronts_bracket_storm_exact(seed, query, tmp_path):
    stormpy = pytest.importorskip("stormpy")
    from storm_util import storm_build_drn, storm_environment
    rm = random_model(seed, "mdp", n_range=(4, 14))
    path = tmp_path / "m.drn"
    path.write_text(rm.drn)
    sm = storm_build_drn(path, exact=True)
    prop = stormpy.parse_properties(query)[0]
    try:
        r = mcadas.check(rm.model, query, precision=1e-4)
    except UnsupportedError as e:
        r = e
    try:
        sr = stormpy.model_checking(sm, prop, environment=storm_environment(True))
    except RuntimeError as e:
        if "no Pareto optimal scheduler that yields finite reward" in str(e):
            # both refuse: every scheduler makes the minimised total reward infinite
            assert isinstance(r, UnsupportedError) and "finite" in str(r)
            return
        # Storm refuses objectives decided in the initial state ("trivial case"); then the
        # objective is 1 for every scheduler and our front must say so (or we refuse for
        # the reason above, which Storm did not get to)
        assert "trivial" in str(e), e
        if isinstance(r, UnsupportedError):
            assert "finite" in str(r)
            return
        init = int(rm.model.initial_states[0])
        hit = [i for i, lab in enumerate(['"goal"', '"b"']) if lab in query
               and rm.model.labels[lab.strip('"')][init]]
        assert hit and all(np.allclose(r.pareto[:, i], 1.0) for i in hit)
        return
    storm_pts = np.array([[float(v) for v in p] for p in sr.get_under_approximation().vertices])
    res = r.multi
    sign = res.work.sign
    # Storm's exact vertices are achievable: inside our outer approximation and within our
    # error of our inner one; our vertices are achievable: inside Storm's exact set
    for v in storm_pts:
        assert res.contains_outer(v, tol=1e-9), (v, r.pareto)
        assert res.inner_distance(v) <= r.error + 1e-9
    for p in r.pareto:
        assert _dominated_distance(storm_pts, p, sign) <= 1e-9, (p, storm_pts)


def test_spec_7_3_numerical_query_against_lp(lane):
    # SPEC 7.3: multi(Pmax=? [F x=400 & t<T_min], P<=0.18 [F crashed]) on the lane model
    from mcadas.adas.tradeoff import auto_deadline
    T = auto_deadline(lane, 400)
    r = mcadas.check(lane, f"multi(Pmax=? [F x=400 & t<{T}], P<=0.18 [F crashed])",
                     scheduler=True)
    work = r.multi.work
    exact, _ = mo.lp_optimum(work, 0, [-np.inf, -0.18])
    assert r.value_lower - 1e-9 <= exact <= r.value_upper + 1e-9
    assert r.value_upper - r.value_lower <= 1e-4
    vals = mo.evaluate_objectives(work, r.scheduler)
    assert vals[0] == pytest.approx(r.value, abs=1e-9) and vals[1] <= 0.18 + 1e-9


def test_plot_pareto_writes_a_figure(split, tmp_path):
    pytest.importorskip("matplotlib")
    from mcadas.results import plot_pareto
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], Pmax=? [F "B"])')
    out = tmp_path / "front.png"
    ax = plot_pareto(r, out)
    assert out.stat().st_size > 1000
    assert ax.get_xlabel() == 'Pmax=? [F "A"]'
    with pytest.raises(ValueError, match="two objectives"):
        plot_pareto(np.zeros((3, 3)))


# ----------------------------------------------------------------------------- precision
def test_explicit_precision_is_honoured_even_when_it_equals_the_engine_default(tmp_path,
                                                                                capsys):
    # 60 vertices on a quarter circle of radius 0.5: a chord between neighbours is 4.4e-5
    # away from the arc, so the default 1e-4 stops at an error above 1e-6
    th = np.linspace(0, np.pi / 2, 60)
    spec = {"s0": [(f"c{i}", {"A": .5 * np.cos(t), "B": .5 * np.sin(t),
                              "X": 1 - .5 * (np.cos(t) + np.sin(t))})
                   for i, t in enumerate(th)],
            "A": [("a", {"A": 1})], "B": [("b", {"B": 1})], "X": [("x", {"X": 1})]}
    m = build(spec, labels={"A": ["A"], "B": ["B"]})
    q = 'multi(Pmax=? [F "A"], Pmax=? [F "B"])'
    default = mcadas.check(m, q)
    assert default.multi.precision == 1e-4 and 1e-6 < default.error <= 1e-4
    fine = mcadas.check(m, q, precision=1e-6)    # 1e-6 is also SolverEnv's default value
    assert fine.multi.precision == 1e-6 and fine.error <= 1e-6
    from mcadas.engine.env import SolverEnv
    assert mcadas.check(m, q, env=SolverEnv(precision=1e-6)).error <= 1e-6
    assert not SolverEnv().precision_explicit and SolverEnv(precision=1e-6).precision_explicit
    # the CLI: --precision 1e-6 is honoured
    from mcadas.cli import main
    from mcadas.models.io import save_model
    save_model(m, tmp_path / "arc.npz")
    assert main(["check", str(tmp_path / "arc.npz"), q, "--precision", "1e-6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["error"] <= 1e-6


def test_cli_adas_pareto_honours_precision(tmp_path, monkeypatch, capsys):
    # the hand-made tables of docs/adas-synthesis.md; the CLI's --precision 1e-6 reaches
    # the multi-objective query unchanged (it used to become the 1e-4 default)
    from mcadas.adas import ADAS_GAINS
    from mcadas.adas import tradeoff as to
    from mcadas.adas.tables import ControlTable
    from mcadas.adas.tablegen import make_tables, save_tables
    from mcadas.cli import main
    shape = (2, 3, 43, 20, 20)
    d = np.arange(1, 44)[None, None, :, None, None]
    vi1 = np.arange(15, 35)[None, None, None, :, None]
    risk = np.clip(0.6 - d / 60, 0, 1) * np.array([1.0, 0.3, 0.4])[None, :, None, None, None]
    control = ControlTable(np.round(np.broadcast_to(risk, shape), 2),
                           np.broadcast_to(6 * vi1, shape), np.broadcast_to(vi1, shape),
                           np.broadcast_to(np.array([6, 6, 4])[None, :, None, None, None],
                                           shape), gains=ADAS_GAINS)
    save_tables(make_tables(control), tmp_path / "tables")
    seen = []
    real = to._api().check

    def spy(model, prop, **kw):
        r = real(model, prop, **kw)
        seen.append(r.multi.precision)          # the precision the front was computed to
        return r

    monkeypatch.setattr(to._api(), "check", spy)
    assert main(["adas", "pareto", "--tables", str(tmp_path / "tables"), "--T", "30",
                 "--precision", "1e-6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert seen == [1e-6] and out["error"] <= 1e-6


def test_adas_pareto_precision_is_passed_through(monkeypatch):
    from mcadas.adas import tradeoff as to
    seen = []
    real = to._api().check

    def spy(model, prop, **kw):
        seen.append(kw.get("precision"))
        return real(model, prop, **kw)

    monkeypatch.setattr(to._api(), "check", spy)
    tr = to._front("liveness", None, build(SPLIT, labels={"A": ["A"], "B": ["B"]}),
                   'multi(Pmax=? [F "A"], Pmax=? [F "B"])', ("A", "B"), 1e-6)
    assert seen == [1e-6] and tr.result.multi.precision == 1e-6


# ----------------------------------------------------------------------------- strict bounds
# s0: "a" reaches A surely, "c" reaches A or B with 1/2 each: max P(F B) = 1/2, and on the
# front P(F A) + P(F B) = 1 (by hand)
HALF = {"s0": [("a", {"A": 1}), ("c", {"A": .5, "B": .5})],
        "A": [("stay", {"A": 1})], "B": [("stay", {"B": 1})]}


@pytest.fixture(scope="module")
def half():
    return build(HALF, labels={"A": ["A"], "B": ["B"]})


@pytest.mark.parametrize("query, expected", [
    # the bound point (0.7, 0.3) lies exactly on the front of SPLIT
    ('multi(P>=0.7 [F "A"], P>=0.3 [F "B"])', True),
    ('multi(P>0.7 [F "A"], P>=0.3 [F "B"])', False),
    ('multi(P>=0.7 [F "A"], P>0.3 [F "B"])', False),
    ('multi(P>0.69 [F "A"], P>0.3 [F "B"])', True),
    # P(F X) = 1 - P(F A) - P(F B) on s0's choices; (A, X) = (0.5, 0.5) is on the front
    ('multi(P>=0.5 [F "A"], P>=0.5 [F "X"])', True),
    ('multi(P>=0.5 [F "A"], P>0.5 [F "X"])', False),
    # min direction: P(F B) <= 0 is met by "a", < 0 by nothing; the same objective bounded
    # from both sides meets at 0.5 ("c") but not strictly
    ('multi(P<=0 [F "B"], P>=1 [F "A"])', True),
    ('multi(P<0 [F "B"])', False),
    ('multi(P<=0.5 [F "A"], P>=0.5 [F "A"])', True),
    ('multi(P<0.5 [F "A"], P>=0.5 [F "A"])', False),
    ('multi(P<=0.5 [F "A"], P>0.5 [F "A"])', False),
])
def test_strict_achievability_decided_exactly_on_ties(split, query, expected):
    r = mcadas.check(split, query)
    assert r.value is expected, (query, r.notes)


def test_strict_constraints_in_numerical_queries(half):
    # >= 0.5 on B forces "c": P(F A) = 1/2; > 0.5 cannot be met at all
    r = mcadas.check(half, 'multi(Pmax=? [F "A"], P>=0.5 [F "B"])')
    assert r.value == pytest.approx(0.5, abs=1e-12)
    assert mcadas.check(half, 'multi(Pmax=? [F "A"], P>0.5 [F "B"])').value == "infeasible"
    # > 0.25: the supremum 0.75 is not attained; the scheduler meets B > 0.25 strictly and
    # loses at most the precision
    r = mcadas.check(half, 'multi(Pmax=? [F "A"], P>0.25 [F "B"])', scheduler=True,
                     precision=1e-4)
    assert r.value_upper >= 0.75 - 1e-12 and r.value_lower >= 0.75 - 1e-4
    assert r.value_upper - r.value_lower <= 1e-4     # the stated gap meets the precision
    vals = mo.evaluate_objectives(r.multi.work, r.scheduler)
    assert vals[1] > 0.25 and vals[0] == pytest.approx(r.value, abs=1e-12)
    assert any("supremum" in n for n in r.notes)
    # with >= the optimum 0.75 is attained
    r = mcadas.check(half, 'multi(Pmax=? [F "A"], P>=0.25 [F "B"])', scheduler=True)
    assert r.value == pytest.approx(0.75, abs=1e-12)


def test_strict_reward_bound_on_a_cyclic_model():
    # the neutral-end-component model: "exit" reaches G surely at cost 1, "gamble" gets
    # G with 1/2 for free; P(F G) = 1 needs cost exactly 1
    m = build({"s0": [("to1", {"s1": 1}), ("exit", {"G": 1})],
               "s1": [("to0", {"s0": 1}), ("gamble", {"G": .5, "B": .5})],
               "G": [("g", {"G": 1})], "B": [("b", {"B": 1})]},
              rewards={("s0", "exit"): 1.0}, labels={"G": ["G"], "B": ["B"]})
    assert mcadas.check(m, 'multi(P>=1 [F "G"], R<=1 [C])').value is True
    assert mcadas.check(m, 'multi(P>=1 [F "G"], R<1 [C])').value is False
    assert mcadas.check(m, 'multi(P>0.5 [F "G"], R<1 [C])').value is True
    r = mcadas.check(m, 'multi(Pmax=? [F "G"], R<1 [C])', precision=1e-6)
    assert 1 - 1e-6 <= r.value < 1 and r.value_upper >= 1 - 1e-12


def test_ties_on_large_models_are_undecided(split, monkeypatch):
    from mcadas.engine import multi_exact
    from mcadas.errors import UndecidedError
    monkeypatch.setattr(multi_exact, "MULTI_EXACT_LIMIT", 2)
    with pytest.raises(UndecidedError, match="undecided.*too large for the exact"):
        mcadas.check(split, 'multi(P>0.7 [F "A"], P>=0.3 [F "B"])')
    # away from the front nothing needs exact arithmetic
    assert mcadas.check(split, 'multi(P>0.6 [F "A"], P>=0.3 [F "B"])').value is True
    assert mcadas.check(split, 'multi(P>0.8 [F "A"], P>=0.3 [F "B"])').value is False


def test_exact_simplex_small_programs():
    from fractions import Fraction as F
    from mcadas.engine.multi_exact import simplex_max
    # max x + y s.t. x + 2y + s = 4, 3x + y + u = 6: optimum at (8/5, 6/5), value 14/5
    A = [[F(1), F(2), F(1), F(0)], [F(3), F(1), F(0), F(1)]]
    assert simplex_max(A, [F(4), F(6)], [F(1), F(1), F(0), F(0)]) == ("optimal", F(14, 5))
    assert simplex_max([[F(1), F(1)]], [F(-1)], [F(1), F(0)])[0] == "infeasible"
    assert simplex_max([[F(1), F(-1)]], [F(0)], [F(1), F(0)])[0] == "unbounded"


# ----------------------------------------------------------------------------- cyclic models
def cyclic_mdp(seed, n_range=(6, 14)):
    """A random cyclic MDP with neutral end components: init 0; G = n-1 and B = n-2
    absorbing targets, X = n-3 an absorbing sink; the other states have 1-3 random choices
    (successors anywhere: cycles) and about half of them a "wait" choice to a partner that
    waits back (an end component without reward); reward r on some rows."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(*n_range))
    G, B, X = n - 1, n - 2, n - 3
    b = ModelBuilder("mdp")
    inner = list(range(n - 3))
    partner = {}
    for s in inner:
        if s not in partner and rng.random() < 0.5:
            t = int(rng.choice(inner))
            if t != s and t not in partner:
                partner[s], partner[t] = t, s
    for s in inner:
        for j in range(int(rng.integers(1, 4))):
            succ = rng.choice(n, size=int(rng.integers(1, 4)), replace=False)
            w = rng.integers(1, 5, size=succ.size).astype(float)
            rew = float(rng.integers(0, 3)) / 2 if rng.random() < .4 else 0.0
            b.add_choice(s, {int(t): float(x) for t, x in zip(succ, w / w.sum())},
                         action=f"c{j}", reward=rew)
        if s in partner:
            b.add_choice(s, {partner[s]: 1.0}, action="wait")
    for s in (X, B, G):
        b.add_choice(s, {s: 1.0}, action="stay")
    b.add_label("goal", [G])
    b.add_label("b", [B])
    m = b.build(initial=0)
    return m.with_(rewards={"r": m.rewards[""]}) if "" in m.rewards else m


CYCLIC_QUERIES = ['multi(Pmax=? [F "goal"], Pmin=? [F "b"])',
                  'multi(Pmax=? [F "goal"], Pmax=? [F "b"])',
                  'multi(Pmax=? [F "goal"], Rmin=? [C])']


def _check_sound_against_lp(m, query, seed, eps=1e-6):
    r = mcadas.check(m, query, precision=eps)
    res = r.multi
    work = res.work
    assert work.layers is False                      # the policy-iteration path
    Y = r.pareto * work.sign
    rng = np.random.default_rng(seed)
    for _ in range(6):
        w = rng.random(work.k) + 1e-3
        exact = mo.lp_weighted(work, w)
        # the vertices are achievable (certified corners), the exact optimum lies inside
        # the outer approximation, and the stated error covers the gap
        assert float((Y @ w).max()) <= exact + 1e-12
        assert res.contains_outer(mo.lp_point(work, w), tol=1e-12)
        assert exact - float((Y @ w).max()) <= (r.error + 1e-12) * w.sum()
    assert res.vertex_error.shape == r.pareto.shape
    assert (res.vertex_error >= 0).all() and (res.vertex_error < 1e-9).all()
    for pt, s in zip(r.pareto, r.schedulers):
        got = mo.evaluate_objectives(work, s) * work.sign
        assert (got >= pt * work.sign - 1e-13).all()     # each scheduler achieves its corner
    return r


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("query", CYCLIC_QUERIES)
def test_cyclic_fronts_are_certified_against_exact_lp(seed, query):
    m = cyclic_mdp(seed)
    r = _check_sound_against_lp(m, query, seed)
    assert not any("could not be certified" in n for n in r.notes)


def test_cyclic_models_have_neutral_end_components():
    # the generator's "wait" pairs are end components without reward: collapsed
    collapsed = 0
    for seed in range(10):
        r = mcadas.check(cyclic_mdp(seed), CYCLIC_QUERIES[0])
        collapsed += r.multi.work.quotient[3] is not None
    assert collapsed >= 5


def test_cyclic_certificate_fallbacks(monkeypatch):
    from mcadas.engine import solvers
    m = cyclic_mdp(11)
    # the Bellman check fails: interval iteration certifies the weighted optima
    monkeypatch.setattr(solvers, "certify", lambda *a, **k: None)
    r = _check_sound_against_lp(m, CYCLIC_QUERIES[0], 11)
    assert any("interval iteration (the Bellman check failed)" in n for n in r.notes)
    # the LU certificate is not trusted either: interval iteration for the vertex values
    monkeypatch.setattr(solvers, "UNIT_ROUNDOFF", 1.0)
    r = _check_sound_against_lp(m, CYCLIC_QUERIES[0], 11)
    assert any("the LU certificate failed" in n for n in r.notes)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("query", CYCLIC_QUERIES)
def test_cyclic_fronts_bracket_storm_sound(seed, query, tmp_path):
    stormpy = pytest.importorskip("stormpy")
    from storm_util import storm_build_drn, storm_environment

    from mcadas.models.io import write_drn
    m = cyclic_mdp(seed)
    write_drn(m, tmp_path / "m.drn")
    sm = storm_build_drn(tmp_path / "m.drn", exact=False)
    sr = stormpy.model_checking(sm, stormpy.parse_properties(query)[0],
                                environment=storm_environment(False))
    r = mcadas.check(m, query, precision=1e-6)
    res = r.multi
    sign = res.work.sign
    under = np.array([[float(v) for v in p] for p in sr.get_under_approximation().vertices])
    over = np.array([[float(v) for v in p] for p in sr.get_over_approximation().vertices])
    storm_eps = 1e-4 * max(1.0, float(np.abs(over).max()))    # Storm's default precision
    # Storm's achievable points: inside our outer approximation, within both errors of our
    # inner one; ours: inside Storm's outer approximation
    for v in under:
        assert res.contains_outer(v, tol=1e-9), (v, r.pareto)
        assert res.inner_distance(v) <= r.error + storm_eps
    exact_under = None
    for p in r.pareto:
        if _dominated_distance(over, p, sign) <= 1e-9:
            continue
        # Storm's sound engine cuts off one of our vertices: then Storm's exact engine must
        # confirm that the vertex is achievable (Storm 2.0's sound value iteration misses
        # the vertex (1, 1) of seed 1's Rmin front, which its exact mode and the LP find)
        if exact_under is None:
            se = storm_build_drn(tmp_path / "m.drn", exact=True)
            er = stormpy.model_checking(se, stormpy.parse_properties(query)[0],
                                        environment=storm_environment(True))
            exact_under = np.array([[float(v) for v in q]
                                    for q in er.get_under_approximation().vertices])
        assert _dominated_distance(exact_under, p, sign) <= 1e-12, (p, over, exact_under)


def test_constrained_pareto_front_by_hand(split, tmp_path, capsys):
    # P(F X) >= 0.2 leaves mass at most 0.8 for A and B: the front is the segment
    # (0.8, 0)-(0, 0.8) (by hand); ignoring the constraint would give (1, 0) and (0, 1)
    q = 'multi(Pmax=? [F "A"], Pmax=? [F "B"], P>=0.2 [F "X"])'
    r = mcadas.check(split, q, precision=1e-6)
    assert np.allclose(r.pareto, [[0, 0.8], [0.8, 0]], atol=1e-12) and r.error <= 1e-6
    assert (r.outer.sum(axis=1) >= 0.8 - 1e-9).all()
    assert (r.outer.sum(axis=1) <= 0.8 + 2 * r.error + 1e-9).all()
    full = r.multi.full_work
    for pt, s in zip(r.pareto, r.schedulers):
        vals = mo.evaluate_objectives(full, s)           # A, B and the constraint X
        assert np.allclose(vals[:2], pt, atol=1e-12) and vals[2] >= 0.2 - 1e-12
    # infeasible constraints
    r = mcadas.check(split, 'multi(Pmax=? [F "A"], Pmax=? [F "B"], P>1 [F "X"])')
    assert r.value == "infeasible" and len(r.pareto) == 0
    from mcadas.cli import main
    from mcadas.models.io import save_model
    save_model(split, tmp_path / "s.npz")
    assert main(["check", str(tmp_path / "s.npz"), q, "--json", "--scheduler",
                 str(tmp_path / "s.json")]) == 0
    assert np.allclose(json.loads(capsys.readouterr().out)["pareto"], [[0, 0.8], [0.8, 0]])
    sch = json.loads((tmp_path / "s.json").read_text())
    assert [e["vertex"] for e in sch] == [0, 1]
    assert all(e["kind"] == "mixture" and "memoryless" in e for e in sch)


@pytest.mark.parametrize("seed", range(8))
def test_constrained_fronts_against_exact_lp(seed):
    m = _random(seed)
    rng = np.random.default_rng(seed)
    t = float(np.round(rng.random() * 0.5, 2))
    q = f'multi(Pmax=? [F "goal"], Pmin=? [F "b"], P>={t} ["a" U "goal"])'
    r = mcadas.check(m, q, precision=1e-5)
    full = r.multi.full_work
    if r.value == "infeasible":
        assert not mo.lp_achievable(full, [-np.inf, -np.inf, t])
        return
    S = full.sign

    def lp_max(u):
        # exact: max u . (sign * x) over the schedulers with the constraint (the LP)
        res, Robj, _ = mo._lp_solve(full, lambda Ro: -(np.append(u, 0) * S) @ Ro,
                                    A_ub=lambda Ro: -(S[2] * Ro[2])[None, :],
                                    b_ub=[-(t - S[2] * full.offset[2])])
        return float(np.append(u, 0) @ (S * (Robj @ res.x + full.offset)))

    Y = r.pareto * r.multi.work.sign
    for _ in range(5):
        u = rng.random(2) + 1e-3
        exact = lp_max(u)
        inner = float((Y @ u).max())
        assert inner <= exact + 1e-9
        assert exact - inner <= (r.error + 1e-9) * u.sum()
    for pt, s in zip(r.pareto, r.schedulers):
        vals = mo.evaluate_objectives(full, s)
        assert np.allclose(vals[:2], pt, atol=1e-9) and vals[2] >= t - 1e-9
    # no reported vertex is dominated by another
    for i, a in enumerate(Y):
        for j, b in enumerate(Y):
            assert i == j or not ((b >= a - 1e-12).all() and (b > a + 1e-12).any())


def test_outer_polygon_by_envelope_equals_pairwise_enumeration():
    # the O(H log H) envelope against the definition: every pairwise intersection of the
    # halfspace lines that satisfies all of them (near-axis normals included)
    rng = np.random.default_rng(0)
    for t in range(400):
        H = int(rng.integers(1, 30))
        W = rng.random((H, 2)) + 1e-7
        if t % 3 == 0:
            W[:, rng.integers(2)] = 1e-7 * rng.random(H) + 1e-8
        W = W / W.sum(axis=1, keepdims=True)
        v = rng.random(H) + 0.5
        low = np.array([-1.0, -1.5])
        Hm = np.vstack([np.hstack([W, -v[:, None]]), np.hstack([-np.eye(2), low[:, None]])])
        A, B = mo._vertices_2d(Hm), mo._envelope_2d(W, v, low)
        assert A.shape == B.shape and np.allclose(A, B, atol=1e-9 * (1 + np.abs(A).max()))

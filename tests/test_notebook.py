"""Notebook ergonomics: short reprs, bounded ``_repr_html_`` tables, ``to_pandas()``, and
``scheduler=True`` on a DTMC saying why there is no scheduler."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest
import scipy.sparse as sp

import mcadas
from mcadas import Dtmc, Mdp, Scheduler, StepScheduler
from mcadas.adas.policy import Policy
from mcadas.api import DTMC_SCHEDULER_NOTE
from mcadas.errors import MissingDependencyError


def _chain(n: int, n_labels: int = 0) -> Dtmc:
    """0 -> 1 -> ... -> n-1 (absorbing), with ``n_labels`` labels l0.. (l_k on state k)."""
    src = np.arange(n)
    dst = np.minimum(src + 1, n - 1)
    labels = {}
    for k in range(n_labels):
        m = np.zeros(n, bool)
        m[k] = True
        labels[f"l{k}"] = m
    return Dtmc.from_arrays(n, src, dst, np.ones(n), initial_states=[0], labels=labels)


def _ladder(n: int) -> Mdp:
    """States 0..n-1 each choose ``safe`` (to the next state) or ``risky`` (crash with 1/2);
    state n is home (absorbing), n+1 crash.  Pmin=? [F crash] = 0: always safe."""
    s = np.arange(n)
    home, crash = n, n + 1
    row_state = np.concatenate([np.repeat(s, 2), [home, crash]])
    # rows 2i (safe): i -> i+1 ; rows 2i+1 (risky): i -> crash 0.5, i+1 0.5
    nxt = np.where(s + 1 < n, s + 1, home)
    row = np.concatenate([2 * s, 2 * s + 1, 2 * s + 1, [2 * n, 2 * n + 1]])
    col = np.concatenate([nxt, np.full(n, crash), nxt, [home, crash]])
    prob = np.concatenate([np.ones(n), np.full(n, 0.5), np.full(n, 0.5), [1.0, 1.0]])
    labels = {"crash": np.arange(n + 2) == crash}
    actions = np.array(["safe", "risky"] * n + ["stay", "stay"], dtype=object)
    return Mdp.from_arrays(n + 2, row_state, row, col, prob, initial_states=[0], labels=labels,
                           action_labels=actions)


def _rows(html: str) -> int:
    return html.count("<tr>")


# ----------------------------------------------------------------------------- models
def test_model_repr_and_html_name_the_sizes_and_labels():
    die = mcadas.load_model(mcadas.example_path("die"))
    assert repr(die) == ("Dtmc(13 states, 20 transitions, labels: deadlock, done, init, six; "
                         "rewards: coin_flips)")
    html = die._repr_html_()
    # die.lab: done on the six dice states 7..12, six on state 12, init on 0
    for piece in ("<b>Dtmc</b>", ">13<", ">20<", "done (6)", "six (1)", "init (1)",
                  "deadlock (0)", "coin_flips", ">s, d<"):
        assert piece in html, piece


def test_model_displays_stay_small_whatever_the_size():
    small, big = _chain(20, n_labels=3), _chain(200_000, n_labels=300)
    assert len(repr(big)) < 250
    assert "(+293 more)" in repr(big)         # 300 labels and "init", 8 written out
    h_small, h_big = small._repr_html_(), big._repr_html_()
    assert len(h_big) < 2 * len(h_small) + 200
    assert ">200000<" in h_big and "(+293 more)" in h_big


def test_mdp_html_shows_choices():
    m = _ladder(3)
    html = m._repr_html_()
    assert "<b>Mdp</b>" in html and ">8<" in html          # 3*2 + 2 choices
    assert repr(m).startswith("Mdp(5 states, 8 choices, 11 transitions")


# ----------------------------------------------------------------------------- results
def test_check_result_html_has_value_bounds_and_no_arrays():
    big = _chain(20_000).with_(labels={"end": np.arange(20_000) == 19_999})
    r = mcadas.check(big, 'P=? [F "end"]')            # the chain reaches its end surely
    html = r._repr_html_()
    assert ">1<" in html and "[1, 1]" in html and ">exact<" in html
    assert "20000 (1 initial)" in html
    assert len(html) < 1500 and len(repr(r)) < 200
    die = mcadas.load_model(mcadas.example_path("die"))
    r = mcadas.check(die, 'P=? [F "six"]')
    assert "0.1666666667" in r._repr_html_()
    assert repr(r).startswith("CheckResult('P=? [F \"six\"]': 0.1666666667")


def test_filter_results_print_briefly():
    die = mcadas.load_model(mcadas.example_path("die"))
    # P(F six) is 1 in state 12 only (six), 0 in the other done states, 1/6 at 0 ...
    r = mcadas.check(die, 'filter(argmax, P=? [F "six"])')
    assert r.value == [12]
    assert repr(r).startswith("CheckResult('filter(argmax, P=? [F \"six\"])': states 12 (")
    r = mcadas.check(die, 'filter(print, P=? [F "six"])')       # 13 states
    assert "(+5 more)}" in repr(r) and "{0: 0.1666666667, 1: " in repr(r)
    assert "(+5 more)}" in r._repr_html_()
    assert len(repr(r)) < 300


def test_scheduler_on_a_dtmc_is_none_with_a_note():
    die = mcadas.load_model(mcadas.example_path("die"))
    r = mcadas.check(die, 'P=? [F "six"]', scheduler=True)
    assert r.scheduler is None
    assert r.notes[-1] == DTMC_SCHEDULER_NOTE
    assert "note(s)" in repr(r) and "a DTMC makes no choices" in r._repr_html_()
    assert r.to_json()["notes"][-1] == DTMC_SCHEDULER_NOTE
    many = mcadas.check_many(die, ['P=? [F "six"]', 'P=? [F "done"]'], scheduler=True)
    assert all(x.notes[-1] == DTMC_SCHEDULER_NOTE and x.scheduler is None for x in many)
    # without scheduler=True, or on an MDP, no such note
    assert DTMC_SCHEDULER_NOTE not in mcadas.check(die, 'P=? [F "six"]').notes
    mdp = mcadas.check(_ladder(2), "Pmin=? [F crash]", scheduler=True)
    assert isinstance(mdp.scheduler, Scheduler) and DTMC_SCHEDULER_NOTE not in mdp.notes


def test_cli_scheduler_on_a_dtmc_says_it_once(tmp_path, capsys):
    from mcadas.cli import main

    rc = main(["check", str(mcadas.example_path("die")), 'P=? [F "six"]',
               "--scheduler", str(tmp_path / "s.json")])
    out, err = capsys.readouterr()
    assert rc == 0
    assert "no scheduler to write" in err and "note" not in out
    assert not (tmp_path / "s.json").exists()


# ----------------------------------------------------------------------------- schedulers
def test_scheduler_repr_counts_choices():
    s = Scheduler(np.array([0, 1, 1, 2]))
    assert repr(s) == "Scheduler(memoryless, 4 states; states per choice 0: 1, 1: 2, 2: 1)"
    html = s._repr_html_()
    assert _rows(html) == 1 + 4                      # header + one row per state
    big = Scheduler(np.zeros(1_000_000, np.int64))
    assert repr(big) == "Scheduler(memoryless, 1000000 states; states per choice 0: 1000000)"
    hb = big._repr_html_()
    assert _rows(hb) == 1 + 12 + 1 and "999988 more row(s)" in hb
    assert len(hb) < 3000


def test_step_scheduler_repr_summarises_the_changes():
    s = StepScheduler(bound=3, first=np.array([0, 1, 0]),
                      changes=((np.array([1]), np.array([0])),
                               (np.array([], np.int64), np.array([], np.int64))))
    assert repr(s) == ("StepScheduler(bound 3, 3 states; 1 choice change(s) over the steps, "
                       "stationary from step 1)")
    html = s._repr_html_()
    assert "1\u21920" in html and "no change" in html and "0: 2, 1: 1" in html
    n, k = 50_000, 400
    rng = np.random.default_rng(0)
    changes = tuple((np.sort(rng.choice(n, 1000, replace=False)), np.ones(1000, np.int64))
                    for _ in range(k - 1))
    big = StepScheduler(bound=k, first=np.zeros(n, np.int64), changes=changes)
    assert len(repr(big)) < 150 and "399000 choice change(s)" in repr(big)
    hb = big._repr_html_()
    assert _rows(hb) == 1 + 12 + 1 and len(hb) < 6000


def test_step_scheduler_from_a_bounded_query():
    # Pmax=? [F<=2 crash] on the ladder: only 'risky' reaches crash, at every step
    r = mcadas.check(_ladder(3), "Pmax=? [F<=2 crash]", scheduler=True)
    assert isinstance(r.scheduler, StepScheduler)
    assert r.value == pytest.approx(0.75)            # 1/2 + 1/2 * 1/2
    assert repr(r.scheduler).startswith("StepScheduler(bound 2, 5 states")


# ----------------------------------------------------------------------------- policies
def _policy(n):
    m = _ladder(n)
    return Policy.from_result(m, mcadas.check(m, "Pmin=? [F crash]", scheduler=True))


def test_policy_to_pandas_is_its_table():
    pd = pytest.importorskip("pandas", reason="pandas is in the test extra")
    pol = _policy(3)
    df = pol.to_pandas()
    assert list(df.columns) == ["state", "action", "value", "visits", "alternatives"]
    assert df["state"].tolist() == [0, 1, 2]
    assert df["action"].tolist() == ["safe"] * 3
    assert df["value"].tolist() == [0.0, 0.0, 0.0]
    assert df["visits"].tolist() == [1.0, 1.0, 1.0]
    # risky at state 0: 1/2 crash + 1/2 * (value 0 of state 1) = 0.5
    assert df["alternatives"].tolist()[0] == "safe=0;risky=0.5"
    assert isinstance(df, pd.DataFrame)


def test_policy_html_is_bounded():
    pol = _policy(5000)
    html = pol._repr_html_()
    assert "5000 reachable decision states of 5000" in html
    assert "expected uses per run: safe 5000" in html
    assert _rows(html) == 1 + 12 + 1 and "4988 more row(s)" in html
    assert len(html) < 5000
    assert repr(pol) == "Policy('Pmin=? [F crash]': 5000 reachable decision states of 5000)"


def test_to_pandas_without_pandas_names_pip_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)      # import pandas -> ImportError
    with pytest.raises(MissingDependencyError, match=re.escape("pip install pandas")) as e:
        _policy(2).to_pandas()
    assert isinstance(e.value, ImportError) and e.value.package == "pandas"
    from mcadas.adas.sweep import SweepResults

    with pytest.raises(ImportError, match=re.escape("pip install pandas")):
        SweepResults([]).to_pandas()


def test_html_escapes_text():
    m = _chain(3).with_(labels={"<b>x</b>": np.array([True, False, False])})
    html = m._repr_html_()
    assert "&lt;b&gt;x&lt;/b&gt;" in html and "<b>x</b>" not in html


def test_synthesis_and_verify_results_have_html():
    from mcadas.adas import Scenario, Tables
    from mcadas.adas.synthesis import synthesize, verify
    from mcadas.adas.tables import AccTable, ControlTable, DmTable

    shape = (2, 3, 43, 20, 20)          # the tables of mcadas.adas.synthesis's docstring
    crash = np.full(shape, 0.5)
    crash[:, 1:] = 0.05
    tables = Tables(ControlTable(crash, np.full(shape, 150), np.full(shape, 30),
                                 np.full(shape, 6)),
                    AccTable(np.ones((80, 20), np.int64)),
                    DmTable(np.full((3, 80, 20), 0.5), np.full((3, 80), 0.5)))
    assert repr(tables) == ("Tables('mcadas': ControlTable(2x3x43x20x20: 3 gain set(s), 100 runs "
                            "per row), AccTable(80x20), DmTable(lane 1 3x80x20, lane 2 3x80))")
    scen = Scenario("average", 25, 15, 50)
    res = synthesize(scen, tables)
    html = res._repr_html_()
    assert "<b>SynthesisResult</b>" in html and str(scen) in html
    assert res.result.summary() in html and res.human_result.summary() in html
    assert f"{res.states} states, {res.choices} choices" in html
    v = verify(scen, tables)
    hv = v._repr_html_()
    assert "<b>VerifyResult</b>" in hv and v.result.summary() in hv
    # Case Study 1's result and its sampled runs: one line each, no arrays
    from mcadas.adas.simulate import sample_runs
    from mcadas.adas.synthesis import PUBLISHED, CaseStudy

    h = sample_runs(res.human_model, 30, seed=1)
    a = sample_runs(res.model, 20, policy=res.policy, seed=2)
    assert re.fullmatch(rf"Runs\(30 runs of at most \d+ steps, 0 truncated, on a "
                        rf"{res.human_model.n_states}-state chain\)", repr(h)), repr(h)
    cs = CaseStudy(res, h, a, PUBLISHED)
    assert repr(cs) == (f"CaseStudy({scen}: crash probability human {res.human_value:.10g}, "
                        f"with ADAS {res.value:.10g}; 30 + 20 sampled runs)")
    html = cs._repr_html_()
    assert "human 0.489, adas 0.242" in html
    assert f"30, crash rate {float(h.crashed.mean()):.0%}" in html


def test_sparse_transitions_are_not_printed():
    m = Dtmc(sp.identity(5000, format="csr"), initial_states=[0])
    assert "0.0" not in repr(m) and len(repr(m)) < 100


def test_multi_objective_results_and_schedulers_print_briefly():
    from mcadas.engine import multiobjective as mo
    from mcadas.models import ModelBuilder

    b = ModelBuilder("mdp")            # docs/multi-objective.md: s0 -> A, B, both halves, X
    b.add_choice("s0", {"A": 1}, action="a")
    b.add_choice("s0", {"B": 1}, action="b")
    b.add_choice("s0", {"A": 0.5, "B": 0.5}, action="c")
    b.add_choice("s0", {"X": 1}, action="d")
    for s in ("A", "B", "X"):
        b.add_choice(s, {s: 1}, action="stay")
        b.add_label(s, [b.state(s)])
    m = b.build(initial="s0")
    front = mcadas.check(m, 'multi(Pmax=? [F "A"], Pmax=? [F "B"])')
    html = front._repr_html_()
    assert "(0, 1), (1, 0)" in html and "2 (one per vertex)" in html
    # P(F A) = 0.7 with P(F B) >= 0.3: play a with 0.7 and b with 0.3 (vertices (1,0), (0,1))
    r = mcadas.check(m, 'multi(Pmax=? [F "A"], P>=0.3 [F "B"])', scheduler=True)
    assert repr(r.scheduler) == "MixtureScheduler(2 deterministic components, weights 0.7, 0.3)"
    rand = mo.mixture_to_randomized(r.multi.work, r.scheduler)
    assert repr(rand) == (f"RandomizedScheduler({rand.probs.size} rows, 2 played with a "
                          f"probability strictly between 0 and 1)")
    assert "MixtureScheduler(" in r._repr_html_()
    from mcadas.adas import Scenario
    from mcadas.adas.tradeoff import RandomizedPolicy, TradeOff

    pol = RandomizedPolicy(r.multi.work.mdp, rand.probs, np.array([0.7, 0.3]),
                           property="P(F A) vs P(F B)")
    assert repr(pol) == (f"RandomizedPolicy('P(F A) vs P(F B)': point (0.7, 0.3); "
                         f"{rand.probs.size} rows, 2 randomised)")
    scen = Scenario("average", 25, 15, 50)
    t = TradeOff("liveness", scen, m, front.property, front, ("A", "B"))
    assert repr(t) == (f"TradeOff(liveness, {scen}: 2 Pareto vertices of (A, B), "
                       f"error {front.error:.3g})")
    assert t._repr_html_() == html


def test_evaluation_repr_names_the_files(tmp_path):
    from mcadas.adas.evaluate import Evaluation

    ev = Evaluation(tmp_path, files={"grid": tmp_path / "grid.csv",
                                     "summary": tmp_path / "summary.md"},
                    seconds={"grid": 2.0, "total": 3.4}, summary="x" * 10_000)
    assert repr(ev) == f"Evaluation({str(tmp_path)!r}: grid.csv, summary.md; 3 s)"

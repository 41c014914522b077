"""Interval models of ADAS scenarios from the run counts of the lane-change table."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import binom

from adas_util import constant_tables
from mcadas.adas.driver import build_human_dtmc
from mcadas.adas.robust import (clopper_pearson, interval_adas_mdp, interval_human_dtmc,
                                robust_synthesize, robust_verify)
from mcadas.adas.scenario import Scenario
from mcadas.adas.synthesis import HEADLINE
from mcadas.adas.tables import Tables
from mcadas.errors import UserError
from mcadas.models import IntervalDtmc, IntervalMdp
import mcadas

SC = Scenario("average", 25, 15, 50)


def tables(crash=0.1, gains=1):
    return constant_tables(gains=gains, crash=crash, dx=150, vf=30, dt=6, acc=1, p1=0.5,
                           p2=0.5)


def with_crash(t: Tables, crash) -> Tables:
    return Tables(replace(t.control, crash=np.asarray(crash, float)), t.acc, t.dm, t.source)


def test_clopper_pearson_solves_its_defining_equations():
    n, alpha = 100, 0.05
    k = np.arange(n + 1)
    lo, hi = clopper_pearson(k, n, alpha)
    # P(X >= k | lo) = alpha/2 and P(X <= k | hi) = alpha/2 (X ~ Binomial(n, p))
    inner = (k > 0) & (k < n)
    np.testing.assert_allclose(binom.sf(k[inner] - 1, n, lo[inner]), alpha / 2, rtol=1e-8)
    np.testing.assert_allclose(binom.cdf(k[inner], n, hi[inner]), alpha / 2, rtol=1e-8)
    # closed forms at the ends
    assert lo[0] == 0 and hi[n] == 1
    assert hi[0] == pytest.approx(1 - (alpha / 2) ** (1 / n), rel=1e-12)
    assert lo[n] == pytest.approx((alpha / 2) ** (1 / n), rel=1e-12)
    assert ((lo <= k / n) & (k / n <= hi)).all()


def test_interval_model_structure_and_bonferroni():
    m, info = interval_human_dtmc(SC, tables(0.1), confidence=0.95)
    assert isinstance(m, IntervalDtmc)
    nominal = build_human_dtmc(SC, tables(0.1), lc_decimals=None)
    assert m.contains(nominal) if m.n_states == nominal.n_states else True
    assert info.rows_used >= 1 and info.runs == 100
    assert info.row_confidence == pytest.approx(1 - 0.05 / info.rows_used)
    lo, hi = clopper_pearson(10, 100, 0.05 / info.rows_used)
    # the crash branches carry exactly these intervals, the others are points
    L, U = m.lower.data, m.upper.data
    wide = U > L
    assert np.isclose(L[wide], lo).sum() + np.isclose(L[wide], 1 - hi).sum() == wide.sum()
    none_info = interval_human_dtmc(SC, tables(0.1), confidence=0.95, correction="none")[1]
    assert none_info.row_confidence == pytest.approx(0.95)


def test_robust_bounds_equal_the_nominal_model_at_the_interval_ends():
    """P(F crash) grows with every lane-change crash probability, so the robust bounds are
    the nominal values of the tables with every estimate moved to its interval's end."""
    t = tables(0.1)
    r = robust_verify(SC, t, confidence=0.9)
    m = r.info.rows_used
    lo, hi = clopper_pearson(10, 100, 0.1 / m)
    v_lo = mcadas.check(build_human_dtmc(SC, with_crash(t, np.full_like(t.control.crash, lo)),
                                         lc_decimals=None), "P=? [F crash]").value
    v_hi = mcadas.check(build_human_dtmc(SC, with_crash(t, np.full_like(t.control.crash, hi)),
                                         lc_decimals=None), "P=? [F crash]").value
    assert r.robust_lower == pytest.approx(v_lo, abs=1e-12)
    assert r.robust_upper == pytest.approx(v_hi, abs=1e-12)
    assert r.robust_lower <= r.value <= r.robust_upper


def test_estimates_of_zero_and_one_still_get_intervals():
    # an estimate of 0 (1) is the lower (upper) end of its interval; the width is positive
    r = robust_verify(SC, tables(0.0), confidence=0.95)
    assert r.robust_lower == pytest.approx(r.value, abs=1e-12) and r.robust_upper > r.value
    r1 = robust_verify(SC, tables(1.0), confidence=0.95)
    assert r1.robust_upper == pytest.approx(r1.value, abs=1e-12) and r1.robust_lower < r1.value


def test_more_runs_narrow_the_interval_and_counts_must_be_integral():
    t = tables(0.1)
    w100 = robust_verify(SC, t, confidence=0.95)
    t400 = Tables(replace(t.control, runs=400), t.acc, t.dm)
    w400 = robust_verify(SC, t400, confidence=0.95)
    assert (w400.robust_upper - w400.robust_lower) < (w100.robust_upper - w100.robust_lower)
    with pytest.raises(UserError, match="not a count out of 7 runs"):
        robust_verify(SC, t, confidence=0.95, runs=7)
    with pytest.raises(UserError, match="strictly between 0 and 1"):
        robust_verify(SC, t, confidence=1.0)


def test_robust_synthesis_orders_its_numbers():
    t = tables(0.2, gains=3)
    t = with_crash(t, np.concatenate([np.full((2, 1, 43, 20, 20), 0.3),
                                      np.full((2, 2, 43, 20, 20), 0.05)], axis=1))
    r = robust_synthesize(SC, t, confidence=0.95)
    assert isinstance(r.model, IntervalMdp)
    assert r.best_case <= r.value <= r.robust_value <= r.nominal_worst + 1e-12
    j = r.to_json()
    assert {"value", "robust_value", "nominal_worst", "confidence"} <= set(j)
    json.dumps(j)


def test_cli_verify_and_synthesize_with_confidence(shared_dir, capsys):
    from mcadas.cli import main

    tabs = shared_dir / "reference" / "cbc_adas" / "tables"
    assert main(["adas", "verify", "--tables", str(tabs / "human_final"), "--confidence",
                 "0.95", "--json"]) == 0
    v = json.loads(capsys.readouterr().out)
    # the published human crash probability with its 95% interval
    assert v["value"] == pytest.approx(0.489, abs=5e-4)
    assert v["robust_lower"] < 0.489 < v["robust_upper"] and v["confidence"] == 0.95
    assert main(["adas", "synthesize", "--tables", str(tabs / "adas_v5"), "--confidence",
                 "0.95", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["value"] == pytest.approx(0.242, abs=5e-4)
    assert s["value"] <= s["robust_value"] <= s["nominal_worst"] + 1e-12
    assert main(["adas", "verify", "--tables", str(tabs / "human_final"), "--confidence",
                 "2"]) == 2
    assert "confidence must lie strictly between 0 and 1" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_robustness_plot(tmp_path, monkeypatch, capsys):
    from mcadas.cli import main

    monkeypatch.setenv("MCADAS_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "robustness.png"
    assert main(["adas", "robustness", "--runs", "20,80", "--system", "human", "-o", str(out),
                 "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    rows = j["rows"]
    assert [r["runs"] for r in rows] == [20, 80]
    for r in rows:
        assert r["lower"] <= r["value"] <= r["upper"]
    # four times the runs: a clearly narrower interval
    w = [r["upper"] - r["lower"] for r in rows]
    assert w[1] < 0.75 * w[0]
    assert out.stat().st_size > 1000


def test_cli_robustness_rejects_bad_input(capsys):
    from mcadas.cli import main

    assert main(["adas", "robustness", "--runs", "100,x"]) == 2
    assert "comma-separated list of integers" in capsys.readouterr().err
    assert main(["adas", "robustness", "-o", "fig.txt"]) == 2
    assert "figures are written as .png" in capsys.readouterr().err

"""Case Study 2 (mcadas.adas.liveness) at the headline scenario with the published tables.

Expected numbers: the reference values of SPEC.md (reference_values/headline_and_checks.csv:
Pmax[F (x=500 & t<20)] = 0.600419302487 from Storm's export, Pmin crash 0.241970562, human
conditional at T = 21 0.95713502015), zeta computed from them, and the theory: the true
conditional optimum is at least zeta, the safest-then-fastest policy is exactly as safe as
the safest, and two different algorithms (exact Dinkelbach passes, restart method with sound
bounds) agree on the conditional optimum.
"""

import numpy as np
import pytest

from mcadas.adas import Scenario, load_tables
from mcadas.adas.assist import build_adas_mdp
from mcadas.adas.liveness import box_plot_scenarios, liveness_row, summary_lines
from mcadas.engine.conditional_mdp import conditional_probabilities
from mcadas.engine.product import PathObjective

TABLES = "reference/cbc_adas/tables"
PMAX20 = 0.600419302487
PMIN = 0.241970562
HUMAN_COND21 = 0.95713502015


@pytest.fixture(scope="module")
def adas_v5(shared_dir):
    return load_tables(shared_dir / TABLES / "adas_v5")


@pytest.fixture(scope="module")
def human_final(shared_dir):
    return load_tables(shared_dir / TABLES / "human_final")


@pytest.fixture(scope="module")
def headline(adas_v5, human_final):
    sc = Scenario("average", 25, 15, 50)
    return {T: liveness_row(sc, adas_v5, T, human_tables=human_final) for T in (20, 21)}


def test_headline_t20_numbers(headline):
    r = headline[20]
    assert r["pmax_liveness"] == pytest.approx(PMAX20, abs=1e-9)
    assert r["pmin_crash"] == pytest.approx(PMIN, abs=1e-9)
    assert r["zeta"] == pytest.approx(PMAX20 / (1 - PMIN), abs=1e-9)   # 0.792
    # the true optimum is above zeta, and its policy arrives less often than the safest
    assert r["conditional_optimum"] > r["zeta"] + 0.02
    assert r["conditional_arrival"] < 1 - PMIN - 0.05
    assert r["conditional_crash"] > PMIN + 0.05
    assert r["conditional_crash"] + r["conditional_arrival"] == pytest.approx(1.0, abs=1e-9)
    # safest-then-fastest: exactly the minimal crash probability
    assert r["safest_crash"] == pytest.approx(PMIN, abs=1e-9)
    assert r["safest_liveness"] <= PMAX20 + 1e-12
    assert r["safest_conditional"] <= r["conditional_optimum"] + 1e-12


def test_human_conditional_matches_reference(headline):
    assert headline[21]["human_conditional"] == pytest.approx(HUMAN_COND21, abs=1e-9)


def test_two_conditional_algorithms_agree_on_the_adas_mdp(adas_v5, headline):
    m = build_adas_mdp(Scenario("average", 25, 15, 50), adas_v5)
    x, t = m.valuations["x"], m.valuations["t"]
    T = np.ones(m.n_states, bool)
    g, c = PathObjective(T, (x == 500) & (t < 20)), PathObjective(T, x == 500)
    i = int(m.initial_states[0])
    restart = conditional_probabilities(m, g, c, opt="max", method="restart").result
    exact = headline[20]["conditional_optimum"]
    assert restart.lower[i] - 1e-9 <= exact <= restart.upper[i] + 1e-9
    assert restart.upper[i] - restart.lower[i] < 1e-5


def test_summary_lines(headline):
    text = "\n".join(summary_lines([headline[20]], 20))
    assert "zeta(T) vs the true conditional optimum" in text
    assert "extra crash risk" in text


def test_box_plot_scenarios_are_the_48_of_the_reference(shared_dir):
    import csv
    ref = shared_dir / "reference/cbc_adas/reference_values/box_plots_48_scenarios.csv"
    with open(ref) as fh:
        rows = {(int(r["v0"]), int(r["v1"]), int(r["x1_0"]), int(r["driver_type"]))
                for r in csv.DictReader(fh)}
    ours = {(s.v0, s.v1, s.x1, s.driver) for s in box_plot_scenarios()}
    assert len(ours) == 144 and ours == rows

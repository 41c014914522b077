"""``mcadas adas build --prism``: the scenario's model as a PRISM file (one command per table
row) that mcadas's PRISM front end builds back to the native builder's model, state for state:
the same states (valuations), the same choices with the same action labels and the same
transition probabilities."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mcadas.adas.assist import Interventions, build_adas_mdp
from mcadas.adas.driver import build_human_dtmc
from mcadas.adas.prism_writer import adas_prism, human_prism, native_action
from mcadas.adas.scenario import Scenario
from mcadas.adas.tables import AccTable, ControlTable, DmTable, Tables, load_tables
from mcadas.prism import build, parse_prism

from conftest import SHARED


def _toy_tables(gains):
    rng = np.random.default_rng(3)
    shape = (2, gains, 43, 20, 20)
    crash = np.round(rng.uniform(0, 0.3, shape), 2)
    crash[0, 0, :5] = 0.0                      # some rows with a single branch
    return Tables(ControlTable(crash, rng.integers(60, 160, shape), rng.integers(15, 35, shape),
                               rng.integers(3, 7, shape)),
                  AccTable(rng.integers(-2, 4, (80, 20))),
                  DmTable(np.round(rng.uniform(0, 1, (3, 80, 20)), 2),
                          np.round(rng.uniform(0, 1, (3, 80)), 2)))


def _same_model(native, text):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = build(parse_prism(text, source="scenario.pm"))
    assert (m.kind, m.n_states, m.n_choices, m.n_transitions) == \
        (native.kind, native.n_states, native.n_choices, native.n_transitions)
    assert m.valuations.names == native.valuations.names
    names = native.valuations.names
    mine = {tuple(int(m.valuations[n][s]) for n in names): s for s in range(m.n_states)}
    perm = np.array([mine[tuple(int(native.valuations[n][s]) for n in names)]
                     for s in range(native.n_states)])         # native state -> file state
    assert perm[native.initial_states].tolist() == m.initial_states.tolist()
    for name in ("crash", "end"):
        assert np.array_equal(m.labels[name][perm], native.labels[name])
    gs, ngs = m.group_starts, native.group_starts
    rows = np.concatenate([np.arange(gs[s], gs[s + 1]) for s in perm])
    assert np.array_equal(np.diff(gs)[perm], np.diff(ngs))
    P = m.transitions[rows][:, perm]
    assert abs(P - native.transitions).max() < 1e-12
    if native.is_mdp:
        got = [native_action(a) for a in m.action_labels[rows]]
        want = list(native.action_labels)
        assert [g for g, w in zip(got, want) if w != "deadlock"] == \
            [w for w in want if w != "deadlock"]
    return m


@pytest.mark.parametrize("scenario", [Scenario("average", 25, 15, 50),
                                      Scenario("aggressive", 30, 22, 40)], ids=str)
def test_human_file_builds_the_native_chain(scenario):
    tables = _toy_tables(1)
    text = human_prism(scenario, tables)
    assert text.count("->") > 5000               # one command per table row
    _same_model(build_human_dtmc(scenario, tables), text)


def test_adas_file_builds_the_native_mdp():
    sc = Scenario("average", 25, 15, 50, length=150)     # a short road keeps it small
    tables = _toy_tables(3)
    text = adas_prism(sc, tables, Interventions(gamma=0.25))
    assert "[suggest_decelerate]" in text and "[steer_C3]" in text and "[accel_p1]" in text
    assert text.count("->") > 13_000
    _same_model(build_adas_mdp(sc, tables, Interventions(gamma=0.25)), text)


def test_published_tables_headline_human():
    d = SHARED / "reference" / "cbc_adas" / "tables" / "human_final"
    if not d.is_dir():
        pytest.skip(f"published tables not found at {d}")
    sc = Scenario("average", 25, 15, 50)
    tables = load_tables(d)
    m = _same_model(build_human_dtmc(sc, tables), human_prism(sc, tables))
    assert m.n_states == 153                     # SPEC.md section 12, B12


def test_cli_writes_the_file(tmp_path, capsys):
    from mcadas.cli import main
    out = tmp_path / "h.pm"
    assert main(["adas", "build", "--driver", "average", "--v0", "25", "--v1", "15", "--x1",
                 "50", "--prism", str(out)]) == 0
    assert "commands" in capsys.readouterr().out
    assert main(["info", str(out)]) == 0
    assert main(["adas", "build", "--driver", "average"]) == 2

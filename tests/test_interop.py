"""mcadas.interop: models to and from stormpy keep states, transitions, labels, rewards,
valuations (from Storm) and choice labels."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mcadas
from mcadas.interop import from_stormpy, to_stormpy

from qvbs_util import QVBS
from storm_util import storm_build_program, storm_program, storm_values

stormpy = pytest.importorskip("stormpy")

pytestmark = pytest.mark.storm


def _path(rel):
    p = QVBS / rel
    if not p.exists():
        pytest.skip(f"QVBS sources not found at {QVBS}")
    return p


@pytest.mark.parametrize("rel,consts", [("mdp/consensus/consensus.2.prism", {"K": 2}),
                                        ("dtmc/brp/brp.prism", {"N": 16, "MAX": 2})])
def test_from_stormpy_equals_native_build(rel, consts):
    path = _path(rel)
    sm = storm_build_program(storm_program(path, consts))
    m = from_stormpy(sm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        native = mcadas.load_model(path, constants=consts)
    assert (m.kind, m.n_states, m.n_choices, m.n_transitions) == \
        (native.kind, native.n_states, native.n_choices, native.n_transitions)
    assert set(m.valuations.names) == set(native.valuations.names)   # Storm: bools first
    for n in m.valuations.names:
        assert np.array_equal(m.valuations[n], native.valuations[n])
    assert abs(m.transitions - native.transitions).max() < 1e-12
    for name in sm.labeling.get_labels():
        if name in native.labels and native.labels[name].any():   # DRN drops empty labels
            assert np.array_equal(m.labels[name], native.labels[name]), name
    assert set(m.rewards) == set(native.rewards)
    if m.is_mdp:
        assert list(m.action_labels) == list(native.action_labels)


def test_to_stormpy_round_trip():
    path = _path("mdp/consensus/consensus.2.prism")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = mcadas.load_model(path, constants={"K": 2})
    sm = to_stormpy(m)
    assert (sm.nr_states, sm.nr_choices, sm.nr_transitions) == \
        (m.n_states, m.n_choices, m.n_transitions)
    assert sorted(sm.labeling.get_states("finished")) == \
        np.flatnonzero(m.labels["finished"]).tolist()
    assert set(sm.reward_models) == {"steps"}
    assert sm.has_choice_labeling()
    back = from_stormpy(sm)
    assert abs(back.transitions - m.transitions).max() < 1e-12
    assert list(back.action_labels) == list(m.action_labels)
    # Storm checks the converted model like mcadas does
    got = storm_values(sm, 'Pmin=? [F "finished"]', exact=False)
    want = mcadas.check(m, 'Pmin=? [F "finished"]')
    assert got[int(sm.initial_states[0])] == pytest.approx(want.value, abs=1e-6)

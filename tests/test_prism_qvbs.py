"""QVBS benchmarks built natively from their PRISM files (no stormpy): state counts as
published in each benchmark's ``index.json`` (or, where index.json was computed from the JANI
translation and differs, as Storm 2.0 builds the PRISM file: pinned here, checked against
stormpy in ``test_prism_storm.py``), and every property with a published result reproduced
within 1e-6 (relative).

Only instances that build in about a second are here; larger ones (1e5..1e7 states) are in
``benchmarks/bench_build_prism.py``.
"""

from __future__ import annotations

import math
import warnings

import pytest

import mcadas
from mcadas.errors import UnsupportedError
from mcadas.pctl.parser import parse_properties

from qvbs_util import QVBS, instance

# (benchmark, model file, open parameters, states if index.json's count is not Storm's)
INSTANCES = [
    ("dtmc/brp", "brp.prism", {"N": 16, "MAX": 2}, None),
    ("dtmc/crowds", "crowds.prism", {"TotalRuns": 3, "CrowdSize": 5}, 1198),
    ("dtmc/egl", "egl.prism", {"N": 5, "L": 2}, None),
    ("dtmc/haddad-monmege", "haddad-monmege.pm", {"N": 20, "p": 0.7}, None),
    ("dtmc/herman", "herman.7.prism", {}, None),
    ("dtmc/leader_sync", "leader_sync.4-4.prism", {}, None),
    ("dtmc/oscillators", "oscillators.3-6-0.1-1.prism", {"mu": 0.1, "lambda": 1.0}, None),
    ("mdp/consensus", "consensus.2.prism", {"K": 2}, None),
    ("mdp/csma", "csma.2-2.prism", {}, None),
    ("mdp/firewire_abst", "firewire_abst.prism", {"delay": 3}, None),
    ("mdp/ij", "ij.10.prism", {}, None),
    ("mdp/philosophers-mdp", "philosophers-mdp.3.prism", {}, 956),
    ("mdp/pnueli-zuck", "pnueli-zuck.3.prism", {}, 2701),
    ("mdp/rabin", "rabin.3.prism", {}, 27766),
    ("mdp/wlan", "wlan.0.prism", {"COL": 0}, None),
    ("mdp/zeroconf", "zeroconf.prism", {"N": 20, "K": 2, "reset": True}, None),
    ("mdp/zeroconf_dl", "zeroconf_dl.prism", {"N": 1000, "K": 1, "reset": True,
                                              "deadline": 10}, None),
]

RTOL = 1e-6


@pytest.fixture(scope="module")
def qvbs_dir():
    if not QVBS.is_dir():
        pytest.skip(f"QVBS sources not found at {QVBS}")
    return QVBS


def _id(inst):
    bench, f, params, _ = inst
    return f"{f}:" + ",".join(f"{k}={v}" for k, v in params.items())


@pytest.mark.parametrize("inst", INSTANCES, ids=[_id(i) for i in INSTANCES])
def test_qvbs_native(inst, qvbs_dir):
    bench, model_file, params, storm_states = inst
    meta = instance(bench, model_file, params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = mcadas.load_model(qvbs_dir / bench / model_file, constants=params)
    assert model.n_states == (storm_states or meta["states"])
    assert model.kind == bench.split("/")[0]
    pf = parse_properties((qvbs_dir / bench / meta["props"]).read_text(),
                          constants=params or None)
    consts = pf.constant_values(params or None)
    checked = 0
    for p in pf:
        if p.name not in meta["results"]:
            continue
        want = meta["results"][p.name]
        try:
            res = mcadas.check(model, p.node, constants=consts or None)
        except UnsupportedError as e:
            pytest.fail(f"{p.name}: {p.node}: unsupported: {e}")
        got = res.value
        if isinstance(want, bool) or math.isinf(want):
            assert got == want, f"{p.name}: got {got}, expected {want}"
        else:
            assert got == pytest.approx(want, rel=RTOL, abs=1e-300), \
                f"{p.name} ({p.node}): got {got!r}, expected {want!r} ({res.method})"
        checked += 1
    assert checked, f"no property of {model_file} has a result in index.json"

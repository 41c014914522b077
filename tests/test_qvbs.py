"""QVBS benchmarks (``../shared/qvbs-src/ahartmanns+qcomp/benchmarks``): small instances are
built with stormpy, exported to DRN and checked with mcadas's defaults; the values must
match the results in each benchmark's ``index.json`` within 1e-6 (relative).

``haddad-monmege`` (N = 20, 100, 300, p = 0.7) is the adversarial case of algorithms.md T10:
P(F target) = 0.7 and an expected number of steps of 3*2^(N-1) - 2.
"""

from __future__ import annotations

import json
import math
import re
import sys

import pytest

import mcadas
from mcadas.errors import UnsupportedError
from mcadas.pctl import ast as A
from mcadas.pctl.parser import parse_properties

from qvbs_util import value_of
from storm_util import QVBS, storm_program, storm_program_to_drn

stormpy = pytest.importorskip("stormpy")

pytestmark = pytest.mark.storm

# (benchmark, model file, open parameters) -- small instances only
INSTANCES = [
    ("dtmc/haddad-monmege", "haddad-monmege.pm", {"N": 20, "p": 0.7}),
    ("dtmc/haddad-monmege", "haddad-monmege.pm", {"N": 100, "p": 0.7}),
    ("dtmc/haddad-monmege", "haddad-monmege.pm", {"N": 300, "p": 0.7}),
    ("dtmc/brp", "brp.prism", {"N": 16, "MAX": 2}),
    ("dtmc/brp", "brp.prism", {"N": 32, "MAX": 3}),
    ("dtmc/crowds", "crowds.prism", {"TotalRuns": 3, "CrowdSize": 5}),
    ("dtmc/herman", "herman.7.prism", {}),
    ("dtmc/leader_sync", "leader_sync.4-4.prism", {}),
    ("dtmc/oscillators", "oscillators.3-6-0.1-1.prism", {"mu": 0.1, "lambda": 1.0}),
    ("dtmc/oscillators", "oscillators.6-6-0.1-1.prism", {"mu": 0.1, "lambda": 1.0}),
    ("mdp/consensus", "consensus.2.prism", {"K": 2}),
    ("mdp/consensus", "consensus.2.prism", {"K": 4}),
    ("mdp/zeroconf", "zeroconf.prism", {"N": 20, "K": 2, "reset": True}),
    ("mdp/zeroconf", "zeroconf.prism", {"N": 1000, "K": 4, "reset": True}),
    ("mdp/csma", "csma.2-2.prism", {}),
    ("mdp/firewire_abst", "firewire_abst.prism", {"delay": 3}),
    ("mdp/ij", "ij.10.prism", {}),
    ("mdp/philosophers-mdp", "philosophers-mdp.3.prism", {}),
    ("mdp/pacman", "pacman.nm", {"MAXSTEPS": 5}),
]

RTOL = 1e-6


def _results(bench, model_file, params):
    """{property name: expected value} for the instance from index.json."""
    sys.set_int_max_str_digits(0)
    index = json.loads((QVBS / bench / "index.json").read_text())
    for f in index["files"]:
        if model_file not in f.get("original-file", []):
            continue
        for inst in f.get("open-parameter-values", []):
            vals = {v["name"]: v["value"] for v in inst.get("values", [])}
            if vals == params:
                return {r["property"]: value_of(r["value"]) for r in inst.get("results", [])}
    raise LookupError(f"no results for {bench}/{model_file} {params}")


def _props_file(bench, model_file):
    index = json.loads((QVBS / bench / "index.json").read_text())
    for f in index["files"]:
        if model_file in f.get("original-file", []):
            return [p for p in f["original-file"] if p != model_file][0]
    raise LookupError(model_file)


def _model_formulas(model_text: str) -> str:
    """The defined constants and ``formula name = expr;`` definitions of a PRISM model, for
    the property parser
    (QVBS properties use them, and the explicit export knows only variables and labels)."""
    text = re.sub(r"//[^\n]*", "", model_text)
    consts = [m.group(0) for m in re.finditer(r"\bconst\s+(?:int\s+|double\s+|bool\s+)?\w+"
                                              r"\s*=[^;]*;", text)]
    formulas = [m.group(0) for m in re.finditer(r"\bformula\s+\w+\s*=[^;]*;", text)]
    return "\n".join(consts + formulas)


def _constant_text(v):
    return "true" if v is True else "false" if v is False else str(v)


@pytest.fixture(scope="module")
def qvbs_dir():
    if not QVBS.is_dir():
        pytest.skip(f"QVBS sources not found at {QVBS}")
    return QVBS


def _id(inst):
    bench, f, params = inst
    return f"{f}:" + ",".join(f"{k}={v}" for k, v in params.items())


@pytest.mark.parametrize("instance", INSTANCES, ids=[_id(i) for i in INSTANCES])
def test_qvbs_instance(instance, qvbs_dir, tmp_path):
    bench, model_file, params = instance
    expected = _results(bench, model_file, params)
    props_text = (_model_formulas((qvbs_dir / bench / model_file).read_text()) + "\n" +
                  (qvbs_dir / bench / _props_file(bench, model_file)).read_text())
    pf = parse_properties(props_text, constants=params or None)
    prog = storm_program(qvbs_dir / bench / model_file,
                         {k: _constant_text(v) for k, v in params.items()})
    sm = storm_program_to_drn(prog, tmp_path / "m.drn")
    model = mcadas.load_model(tmp_path / "m.drn")
    assert model.n_states == sm.nr_states
    consts = pf.constant_values(params or None)
    checked = 0
    for p in pf:
        if p.name not in expected:
            continue
        want = expected[p.name]
        try:
            res = mcadas.check(model, p.node, constants=consts or None)
        except UnsupportedError as e:
            pytest.fail(f"{p.name}: {p.node}: unsupported: {e}")
        got = res.value
        if isinstance(want, bool):
            assert got is want or got == want, f"{p.name}: got {got}, expected {want}"
        elif math.isinf(want):
            assert got == want, f"{p.name}: got {got}, expected {want}"
        else:
            assert got == pytest.approx(want, rel=RTOL, abs=1e-300), \
                f"{p.name} ({p.node}): got {got!r}, expected {want!r} ({res.method})"
            if res.lower is not None and not isinstance(p.node, A.Filter):
                s = int(model.initial_states[0])
                assert res.lower[s] * (1 - 1e-9) <= want <= res.upper[s] * (1 + 1e-9), \
                    f"{p.name}: bounds [{res.lower[s]}, {res.upper[s]}] miss {want}"
        checked += 1
    assert checked, f"no property of {model_file} has a result in index.json"


def test_haddad_monmege_adversarial(qvbs_dir, tmp_path):
    """T10: for N=20 naive value iteration is far off (mcadas's method='value' stops at
    0.272, tagged as an estimate; not run here: 5 s); the defaults give 0.7 +- 1e-6 with a
    guarantee and T(F Done) = 3*2^(N-1) - 2 = 1572862."""
    bench = "dtmc/haddad-monmege"
    prog = storm_program(qvbs_dir / bench / "haddad-monmege.pm", {"N": 20, "p": 0.7})
    storm_program_to_drn(prog, tmp_path / "h.drn")
    m = mcadas.load_model(tmp_path / "h.drn")
    r = mcadas.check(m, 'P=? [F "Target"]')
    assert abs(r.value - 0.7) <= 1e-6 * 0.7
    assert r.accuracy in ("exact", "bounded")
    t = mcadas.check(m, 'T=? [F "Done"]')
    truth = 3 * 2 ** 19 - 2
    assert t.value == pytest.approx(truth, rel=1e-6)
    # a certified linear solve: the bounds must bracket the truth
    assert t.accuracy == "bounded"
    assert t.lower[0] <= truth <= t.upper[0], (t.lower[0], t.upper[0])

"""PRISM's own regression tests: the models under
``prism-tests/functionality/verify/`` (in ``../shared/qvbs-src``) with ``.props`` files that
carry ``// RESULT: value`` lines.

Each model is built with stormpy (all labels and reward models, state valuations), exported
to DRN, loaded with mcadas (which evaluates ``s=1`` against the valuations), and every
property with a RESULT is checked with mcadas's defaults and compared with the RESULT
(relative 1e-6; Infinity exactly).  Properties mcadas does not support are skipped with the
reason and counted (see ``test_zz_unsupported_report``); everything else must match.
"""

from __future__ import annotations

import collections
import math

import pytest

import mcadas
from mcadas.errors import UnsupportedError

from storm_util import PRISM_TESTS, storm_program, storm_program_to_drn
from test_golden import parse_result, read_result_props, result_matches

stormpy = pytest.importorskip("stormpy")

pytestmark = pytest.mark.storm

VERIFY = PRISM_TESTS / "functionality" / "verify"
MODEL_EXTS = (".prism", ".nm", ".pm")
MAX_STATES = 50_000      # "small" models only

# Constants for the models that need them, by file name (none of the current ones does).
CONSTANTS: dict[str, dict] = {}


def _prop_files():
    if not VERIFY.is_dir():
        return []
    out = []
    for props in sorted(VERIFY.rglob("*.props")):
        model = props.with_name(props.name[:-len(".props")])
        # interval models (idtmcs/, imdps/): stormpy's default build rejects interval
        # updates; they are checked by mcadas alone in test_prism_regression_interval.py
        if props.parent.name in ("idtmcs", "imdps"):
            continue
        if model.suffix in MODEL_EXTS and model.exists():
            out.append(props)
    return out


PROP_FILES = _prop_files()
SKIPPED = collections.Counter()
CHECKED = collections.Counter()
_MODELS = {}


def _model(model_path, tmp_path_factory):
    if model_path not in _MODELS:
        prog = storm_program(model_path, CONSTANTS.get(model_path.name))
        drn = tmp_path_factory.mktemp("prism") / (model_path.stem + ".drn")
        sm = storm_program_to_drn(prog, drn)
        if sm.nr_states > MAX_STATES:
            _MODELS[model_path] = None
        else:
            _MODELS[model_path] = mcadas.load_model(drn)
    return _MODELS[model_path]


def _cases():
    cases = []
    for props in PROP_FILES:
        model = props.with_name(props.name[:-len(".props")])
        for line, prop, result, _ in read_result_props(props):
            cases.append(pytest.param(model, prop, result,
                                      id=f"{model.relative_to(VERIFY)}:{line}"))
    return cases


@pytest.fixture(scope="module", autouse=True)
def _need_shared():
    if not VERIFY.is_dir():
        pytest.skip(f"PRISM regression tests not found at {VERIFY}")


def test_prism_tests_present():
    if not VERIFY.is_dir():
        pytest.skip(f"PRISM regression tests not found at {VERIFY}")
    assert PROP_FILES, f"no .props files with models under {VERIFY}"


@pytest.mark.parametrize("model_path,prop,result", _cases())
def test_prism_result(model_path, prop, result, tmp_path_factory):
    model = _model(model_path, tmp_path_factory)
    if model is None:
        SKIPPED["model too large"] += 1
        pytest.skip(f"{model_path.name} has more than {MAX_STATES} states")
    want = parse_result(result)
    if want is None:
        SKIPPED[f"RESULT not a value ({result})"] += 1
        pytest.skip(f"RESULT {result!r} is not a value")
    try:
        res = mcadas.check(model, prop)
    except UnsupportedError as e:
        reason = str(e).split(";")[0].split(":")[0][:80]
        SKIPPED[f"unsupported: {reason}"] += 1
        pytest.skip(f"mcadas does not support {prop!r}: {e}")
    CHECKED[model_path.name] += 1
    got = res.value
    assert result_matches(got, want), f"{model_path.name}: {prop}: got {got}, PRISM {result}"
    if not res.is_boolean and isinstance(want, float) and math.isfinite(want):
        s = int(model.initial_states[0])
        tol = 1e-9 * (1 + abs(want))
        assert res.lower[s] - tol <= want <= res.upper[s] + tol, \
            f"{prop}: bounds [{res.lower[s]}, {res.upper[s]}] miss {want}"


def test_zz_unsupported_report(capsys):
    """Prints how many properties were checked and which were skipped (run with -s)."""
    with capsys.disabled():
        print(f"\nPRISM regression: checked {sum(CHECKED.values())} "
              f"({dict(CHECKED)}); skipped {dict(SKIPPED)}")

"""Differential tests: mcadas against Storm (exact mode) on hundreds of random DTMCs and MDPs.

Every model comes from a seeded ``numpy.random.default_rng`` (2..30 states, 1..3 choices,
1..3 successors, rational probabilities with denominators up to 10, absorbing states,
self-loops and short cycles, zero and positive rewards).  Storm builds the same model from
exact DRN text (rational arithmetic) and checks every property on all states in its exact
mode; mcadas checks it under several methods.  Per-state values must agree within 1e-6
(relative for large rewards), infinities exactly, truth values exactly.  For MDPs the
scheduler mcadas extracts is played on its induced DTMC, which must reproduce the value on
every state.

Operators Storm cannot check itself are compared against a composition of Storm results:
``G`` and ``G<=k`` through ``1 - P[F ...]`` with min/max swapped, and ``U>=k`` through
``k`` backward steps (numpy) on top of Storm's unbounded ``U`` values.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
import pytest

import mcadas
from mcadas.errors import UnsupportedError
from mcadas.models import Scheduler
from mcadas.pctl.parser import parse_property

from storm_util import assert_values_match, random_model, storm_build_drn, storm_values

stormpy = pytest.importorskip("stormpy")

pytestmark = pytest.mark.storm

N_DTMC = 150          # random DTMCs
N_MDP = 195           # random MDPs
BATCH = 15            # seeds per test case
SAMPLE = 0.5          # fraction of the properties checked on each model

DTMC_METHODS = ("auto", "linear", "interval", "topological", "elimination")
MDP_METHODS = ("auto", "interval", "policy", "topological")
LOOSE_METHODS = ("value",)   # estimates: compared loosely

# Thresholds chosen away from the small rationals the models produce.
THR = 0.4873
THR2 = 0.3137

# Constructs mcadas reports as unsupported, by design (counted, not failures).  None is left
# since Rmax [C] with zero-reward end components became supported.
KNOWN_UNSUPPORTED: tuple[str, ...] = ()
# how many checks of the whole run meet them (the seeds are fixed, so this is exact)
PINNED_UNSUPPORTED = 0


@dataclass(frozen=True)
class Case:
    """One property: mcadas text, Storm text (or a composition), and what to run."""

    ours: str
    storm: str | None             # None: computed by `compose`
    solver: bool = True           # solver-dependent: run under every method
    sched: bool = True            # MDP: re-check the extracted scheduler
    complement: bool = False      # Storm value is 1 - storm(...)
    lower_steps: tuple | None = None   # (phi, psi, k): U>=k by composition


def _flip(o):
    return {"min": "max", "max": "min", "": ""}[o]


def cases(kind: str) -> list[Case]:
    opts = [""] if kind == "dtmc" else ["min", "max"]
    out = []
    for o in opts:
        f = _flip(o)
        po = "Pmin" if kind == "mdp" else "P"      # P>p on an MDP is universal: Pmin
        out += [
            Case(f'P{o}=? [F "goal"]', f'P{o}=? [F "goal"]'),
            Case(f'P{o}=? ["a" U "goal"]', f'P{o}=? ["a" U "goal"]'),
            Case(f'P{o}=? ["a" U "b"]', f'P{o}=? ["a" U "b"]'),
            Case(f'P{o}=? [G "a"]', f'P{f}=? [F !"a"]', complement=True),
            Case(f'P{o}=? [G !"goal"]', f'P{f}=? [F "goal"]', complement=True),
            Case(f'P{o}=? [X "goal"]', f'P{o}=? [X "goal"]', solver=False),
            Case(f'P{o}=? [F<=3 "goal"]', f'P{o}=? [F<=3 "goal"]', solver=False,
                 sched=False),
            Case(f'P{o}=? ["a" U<=4 "goal"]', f'P{o}=? ["a" U<=4 "goal"]', solver=False,
                 sched=False),
            Case(f'P{o}=? [G<=3 "a"]', f'P{f}=? [F<=3 !"a"]', solver=False, sched=False,
                 complement=True),
            Case(f'P{o}=? [F[2,4] "goal"]', f'P{o}=? [F[2,4] "goal"]', solver=False,
                 sched=False),
            Case(f'P{o}=? [F=2 "goal"]', f'P{o}=? [F[2,2] "goal"]', solver=False,
                 sched=False),
            Case(f'P{o}=? ["a" U>=2 "goal"]', None, solver=False, sched=False,
                 lower_steps=('"a"', '"goal"', 2, o)),
            Case(f'P{o}=? [F>=3 "goal"]', None, solver=False, sched=False,
                 lower_steps=("true", '"goal"', 3, o)),
            Case(f'R{o}=? [F "goal"]', f'R{o}=? [F "goal"]'),
            Case(f'R{{"r"}}{o}=? [F "b"]', f'R{{"r"}}{o}=? [F "b"]'),
            Case(f'R{o}=? [C]', f'R{o}=? [C]'),
            Case(f'T{o}=? [F "goal"]', f'T{o}=? [F "goal"]'),
            Case(f'R{o}=? [C<=3]', f'R{o}=? [C<=3]', solver=False, sched=False),
            Case(f'R{o}=? [C<=0]', f'R{o}=? [C<=0]', solver=False, sched=False),
            Case(f'R{o}=? [I=2]', f'R{o}=? [I=2]', solver=False, sched=False),
            Case(f'R{o}=? [I=0]', f'R{o}=? [I=0]', solver=False, sched=False),
            # nested operators (inner bound without min/max is universal on MDPs)
            Case(f'P{o}=? [F P>{THR} [X "a"]]', f'P{o}=? [F {po}>{THR} [X "a"]]',
                 sched=False),
            Case(f'P{o}=? ["a" U P>=1 [F "goal"]]', f'P{o}=? ["a" U {po}>=1 [F "goal"]]',
                 sched=False),
            # P<p [G a] (universal: Pmax(G a) < p) is Pmin(F !a) > 1-p
            Case(f'R{o}=? [F P<{THR2} [G "a"]]', f'R{o}=? [F {po}>{1 - THR2:.4f} [F !"a"]]',
                 sched=False),
            Case(f'R{o}=? [F P>0 [X "goal"]]', f'R{o}=? [F {po}>0 [X "goal"]]', sched=False),
        ]
    if kind == "mdp":
        out += [
            Case(f'Pmax>={THR} [F "goal"]', f'Pmax>={THR} [F "goal"]', solver=False),
            Case(f'P>={THR} [F "goal"]', f'Pmin>={THR} [F "goal"]', solver=False),
            Case(f'P<{THR2} ["a" U "goal"]', f'Pmax<{THR2} ["a" U "goal"]', solver=False),
            Case('R<=3.1373 [F "goal"]', 'Rmax<=3.1373 [F "goal"]', solver=False),
        ]
    else:
        out += [
            Case(f'P>={THR} [F "goal"]', f'P>={THR} [F "goal"]', solver=False),
            Case(f'P<{THR2} ["a" U "goal"]', f'P<{THR2} ["a" U "goal"]', solver=False),
            Case('R<=3.1373 [F "goal"]', 'R<=3.1373 [F "goal"]', solver=False),
            Case('S=? ["a"]', 'S=? ["a"]'),
            Case('S=? ["goal" | "b"]', 'LRA=? ["goal" | "b"]', solver=False),
            Case('R=? [S]', 'R=? [S]'),
            Case('S>0.2137 ["a"]', 'S>0.2137 ["a"]', solver=False),
            Case('P=? [F S>0.2137 ["a"]]', 'P=? [F S>0.2137 ["a"]]', solver=False),
        ]
    return out


DTMC_CASES = cases("dtmc")
MDP_CASES = cases("mdp")
_PARSED = {}


def _parsed(text):
    if text not in _PARSED:
        _PARSED[text] = parse_property(text)
    return _PARSED[text]


def _lower_steps_oracle(rm, smodel, phi, psi, k, o):
    """P(phi U>=k psi) = k steps of 'phi ? opt_rows P x : 0' on top of Storm's P(phi U psi)."""
    model = rm.model
    y = storm_values(smodel, f'P{o}=? [{phi} U {psi}]')
    a = (np.ones(model.n_states, bool) if phi == "true"
         else mcadas.check(model, phi).values.astype(bool))
    P = model.transitions
    x = y
    for _ in range(k):
        q = P @ x
        if model.is_mdp:
            red = np.maximum if o == "max" else np.minimum
            q = red.reduceat(q, model.group_starts[:-1])
        x = np.where(a, q, 0.0)
    return x


def _storm(rm, smodel, case, cache):
    key = case.ours
    if key not in cache:
        if case.lower_steps is not None:
            v = _lower_steps_oracle(rm, smodel, *case.lower_steps)
        elif case.storm is None:
            v = None
        else:
            v = storm_values(smodel, case.storm)
            if case.complement:
                v = 1.0 - v
        cache[key] = v
    return cache[key]


def _dtmc_property(text: str) -> str:
    """The same property for the induced DTMC (drop min/max of the outer operator)."""
    for op in ("Pmin", "Pmax", "Rmin", "Rmax", "Tmin", "Tmax"):
        if text.startswith(op):
            return op[0] + text[4:]
    if text.startswith('R{"r"}min') or text.startswith('R{"r"}max'):
        return 'R{"r"}' + text[9:]
    return text


STATS = collections.Counter()


def _plan(seed: int, kind: str) -> list[tuple[Case, tuple[str, ...]]]:
    """The properties a model checks and the methods each runs under.

    To stay fast, each model checks a random half of the properties, each under 'auto'
    and one other method (and sometimes plain value iteration); over the hundreds of
    models every (property, method) pair is covered (test_the_sampling_plan_covers...)."""
    methods = DTMC_METHODS if kind == "dtmc" else MDP_METHODS
    all_cases = DTMC_CASES if kind == "dtmc" else MDP_CASES
    pick = np.random.default_rng(seed + 7919)
    keep = pick.random(len(all_cases)) < SAMPLE
    out = []
    for case, kept in zip(all_cases, keep):
        if not kept:
            continue
        run: tuple[str, ...] = ("auto",)
        if case.solver:
            run += (methods[1 + int(pick.integers(len(methods) - 1))],)
            if pick.random() < 0.25:
                run += LOOSE_METHODS
        out.append((case, run))
    return out


DTMC_SEEDS = range(N_DTMC // BATCH * BATCH)
MDP_SEEDS = range(10_000, 10_000 + N_MDP // BATCH * BATCH)


def _check_model(seed: int, kind: str, tmp_path):
    rm = random_model(seed, kind)
    path = tmp_path / f"{kind}{seed}.drn"
    path.write_text(rm.drn)
    smodel = storm_build_drn(path, exact=True)
    assert smodel.nr_states == rm.model.n_states
    assert smodel.nr_choices == rm.model.n_choices
    cache = {}
    for case, run in _plan(seed, kind):
        theirs = _storm(rm, smodel, case, cache)
        if theirs is None:
            STATS["no oracle"] += 1
            continue
        what = f"seed {seed} {kind} {case.ours}"
        for method in run:
            want_sched = kind == "mdp" and case.sched and method == "auto"
            try:
                res = mcadas.check(rm.model, _parsed(case.ours), method=method,
                                   scheduler=want_sched)
            except UnsupportedError as e:
                if any(k in str(e) for k in KNOWN_UNSUPPORTED):
                    STATS[f"unsupported: {str(e)[:60]}"] += 1
                    break
                raise AssertionError(f"{what} [{method}]: unsupported: {e}") from e
            except Exception as e:
                raise AssertionError(f"{what} [{method}]: {type(e).__name__}: {e}") from e
            loose = method in LOOSE_METHODS
            assert_values_match(res.values, theirs, f"{what} [{method}]",
                                atol=1e-3 if loose else 1e-6,
                                rtol=1e-3 if loose else 1e-6)
            STATS["value checks"] += 1
            if res.values.dtype != np.bool_ and res.lower is not None and not loose:
                fin = np.isfinite(theirs)
                tol = 1e-9 * (1 + np.abs(theirs[fin]))
                assert (res.lower[fin] <= theirs[fin] + tol).all(), f"{what} [{method}] lower"
                assert (res.upper[fin] >= theirs[fin] - tol).all(), f"{what} [{method}] upper"
            if want_sched:
                assert isinstance(res.scheduler, Scheduler), f"{what}: no scheduler"
                dt = rm.model.induced_dtmc(res.scheduler)
                ind = mcadas.check(dt, _parsed(_dtmc_property(case.ours)))
                assert_values_match(ind.values, theirs, f"{what}: induced DTMC of the "
                                    f"scheduler")
                STATS["scheduler checks"] += 1
            STATS[f"method {method}"] += 1


@pytest.mark.parametrize("batch", range(N_DTMC // BATCH))
def test_random_dtmcs(batch, tmp_path):
    for seed in range(batch * BATCH, (batch + 1) * BATCH):
        _check_model(seed, "dtmc", tmp_path)
        STATS["dtmc models"] += 1


@pytest.mark.parametrize("batch", range(N_MDP // BATCH))
def test_random_mdps(batch, tmp_path):
    for seed in range(10_000 + batch * BATCH, 10_000 + (batch + 1) * BATCH):
        _check_model(seed, "mdp", tmp_path)
        STATS["mdp models"] += 1


@pytest.mark.parametrize("kind", ["dtmc", "mdp"])
def test_the_sampling_plan_covers_every_property_under_every_method(kind):
    seeds = DTMC_SEEDS if kind == "dtmc" else MDP_SEEDS
    methods = DTMC_METHODS if kind == "dtmc" else MDP_METHODS
    all_cases = DTMC_CASES if kind == "dtmc" else MDP_CASES
    pairs = collections.Counter()
    for seed in seeds:
        for case, run in _plan(seed, kind):
            for method in run:
                pairs[case.ours, method] += 1
    for case in all_cases:
        wanted = methods + LOOSE_METHODS if case.solver else ("auto",)
        for method in wanted:
            assert pairs[case.ours, method] >= 3, (case.ours, method, pairs[case.ours, method])


def test_zz_summary(capsys):
    """After all batches ran (the default run): every case had an oracle, every method and
    the scheduler re-check were exercised, and exactly the pinned number of checks met the
    one construct mcadas refuses by design."""
    if STATS["dtmc models"] != len(DTMC_SEEDS) or STATS["mdp models"] != len(MDP_SEEDS):
        pytest.skip("summary of the whole differential run: run all test_random_* batches")
    with capsys.disabled():
        print("\nstorm differential:", dict(sorted(STATS.items())))
    assert STATS["no oracle"] == 0
    for method in set(DTMC_METHODS + MDP_METHODS + LOOSE_METHODS):
        assert STATS[f"method {method}"] > 0, method
    assert STATS["scheduler checks"] > 0 and STATS["value checks"] > 0
    unsupported = {k: v for k, v in STATS.items() if k.startswith("unsupported")}
    assert sum(unsupported.values()) == PINNED_UNSUPPORTED, unsupported

"""Helpers for the tests that compare mcadas against Storm (stormpy) and published results.

* :func:`random_model` makes a small random DTMC or MDP with rational probabilities (as an
  mcadas model and as exact DRN text for Storm): absorbing states, self-loops, cycles, zero
  and positive rewards, so that end-component traps (Pmax, zero-reward Rmin) and infinite
  rewards occur.
* :func:`storm_values` checks a property in Storm (exact or sound mode) on all states.
* :func:`assert_values_match` compares per-state values: the infinity pattern exactly,
  finite values within an absolute/relative tolerance.
* :func:`storm_program_to_drn` builds a PRISM program in Storm and exports it as DRN with
  state valuations and choice labels (what mcadas reads).

stormpy is a test-time oracle only; it is imported lazily here so that this module can be
imported without it.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from mcadas.models import Dtmc, Mdp, RewardModel

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PRISM_TESTS = SHARED / "qvbs-src" / "prismmodelchecker+prism" / "prism-tests"
QVBS = SHARED / "qvbs-src" / "ahartmanns+qcomp" / "benchmarks"

_DENOMS = (1, 2, 3, 4, 5, 6, 8, 10)


# ----------------------------------------------------------------------------- random models
class RandomModel:
    """A random model as an mcadas model plus the exact DRN text of the same model."""

    def __init__(self, model, drn: str, seed: int):
        self.model, self.drn, self.seed = model, drn, seed

    def __repr__(self):
        return f"RandomModel(seed={self.seed}, {self.model!r})"


def _split(rng, k: int) -> list[Fraction]:
    """k positive rationals with a small denominator summing to 1."""
    if k == 1:
        return [Fraction(1)]
    while True:
        d = int(rng.choice([dd for dd in _DENOMS if dd >= k]))
        cuts = np.sort(rng.choice(np.arange(1, d), size=k - 1, replace=False))
        parts = np.diff(np.concatenate([[0], cuts, [d]]))
        if (parts > 0).all():
            return [Fraction(int(p), d) for p in parts]


def _frac_text(x: Fraction) -> str:
    return str(x.numerator) if x.denominator == 1 else f"{x.numerator}/{x.denominator}"


def random_model(seed: int, kind: str, *, n_range=(2, 30), max_choices: int = 3,
                 max_succ: int = 3) -> RandomModel:
    """A random DTMC (``kind='dtmc'``) or MDP (``'mdp'``) from ``numpy.random.default_rng``.

    Labels ``a`` (about half the states), ``b`` and ``goal`` (a few); reward structure ``r``
    with state and action rewards, many of them zero (zero-reward end components) and some
    fractional.  About 15% of the states are absorbing; successors favour the state itself and
    nearby states, which gives self-loops and cycles.
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    is_mdp = kind == "mdp"
    absorbing = rng.random(n) < 0.15
    choices: list[list[list[tuple[int, Fraction]]]] = []
    for s in range(n):
        if absorbing[s]:
            choices.append([[(s, Fraction(1))]])
            continue
        k = int(rng.integers(1, max_choices + 1)) if is_mdp else 1
        cs = []
        for _ in range(k):
            m = int(rng.integers(1, min(max_succ, n) + 1))
            pool = np.arange(n)
            w = np.ones(n)
            w[s] += 1.0                                  # self-loops are common
            w[max(0, s - 2):s + 3] += 1.0                # so are short cycles
            succ = rng.choice(pool, size=m, replace=False, p=w / w.sum())
            cs.append(sorted(zip(succ.tolist(), _split(rng, m))))
        choices.append(cs)
    labels = {
        "a": rng.random(n) < 0.55,
        "b": rng.random(n) < 0.3,
        "goal": rng.random(n) < 0.2,
    }
    for mask in labels.values():     # Storm only knows labels that some state carries
        if not mask.any():
            mask[int(rng.integers(n))] = True
    vals = np.array([0, 0, 0, 1, 2, 3, 0.5])
    state_rew = rng.choice(vals, size=n)
    n_rows = sum(len(c) for c in choices)
    act_rew = np.where(rng.random(n_rows) < 0.3, rng.choice([1.0, 2.0, 0.5], size=n_rows), 0.0)
    init = [int(rng.integers(n))]

    # mcadas model
    rows, cols, probs, row_state = [], [], [], []
    r = 0
    for s, cs in enumerate(choices):
        for c in cs:
            for t, p in c:
                rows.append(r)
                cols.append(t)
                probs.append(float(p))
            row_state.append(s)
            r += 1
    rewards = {"r": RewardModel(state=state_rew, action=act_rew if is_mdp else None)}
    if not is_mdp:
        # DTMC: fold action rewards into the state reward (a DTMC row is its state)
        rewards = {"r": RewardModel(state=state_rew + act_rew)}
    if is_mdp:
        model = Mdp.from_arrays(n, row_state, rows, cols, probs, initial_states=init,
                                labels=labels, rewards=rewards)
    else:
        model = Dtmc.from_arrays(n, rows, cols, probs, initial_states=init, labels=labels,
                                 rewards=rewards)

    # exact DRN text
    lines = ["// random model for the differential tests", f"@type: {'MDP' if is_mdp else 'DTMC'}",
             "@parameters", "", "@reward_models", "r", "@nr_states", str(n), "@nr_choices",
             str(n_rows), "@model"]
    r = 0
    for s, cs in enumerate(choices):
        srew = state_rew[s] if is_mdp else state_rew[s] + act_rew[s]
        labs = [k for k in ("a", "b", "goal") if labels[k][s]]
        if s in init:
            labs.insert(0, "init")
        lines.append(f"state {s} [{_frac_text(Fraction(srew))}] {' '.join(labs)}".rstrip())
        for i, c in enumerate(cs):
            arew = act_rew[r] if is_mdp else 0.0
            lines.append(f"\taction {i} [{_frac_text(Fraction(arew))}]")
            for t, p in c:
                lines.append(f"\t\t{t} : {_frac_text(p)}")
            r += 1
    return RandomModel(model, "\n".join(lines) + "\n", seed)


# ----------------------------------------------------------------------------- Storm
def storm_build_drn(path, exact: bool = True):
    import stormpy
    if exact:
        from stormpy.numbers.developer.gmp import Rational
        return stormpy.build_model_from_drn[Rational](str(path))
    return stormpy.build_model_from_drn(str(path))


def storm_environment(exact: bool):
    import stormpy
    return stormpy.environments.exact() if exact else stormpy.environments.sound()


def _to_float(v) -> float:
    if isinstance(v, float):
        return v
    s = str(v)
    if s in ("inf", "Inf", "infinity"):
        return float("inf")
    try:
        return float(v)
    except (TypeError, ValueError):
        return float(Fraction(s))


def storm_values(smodel, prop: str, *, exact: bool = True, context=None):
    """Per-state values (float array, inf for infinity) or truth values (bool array)."""
    import stormpy
    props = stormpy.parse_properties(prop, context) if context is not None else \
        stormpy.parse_properties(prop)
    res = stormpy.model_checking(smodel, props[0], environment=storm_environment(exact),
                                 only_initial_states=False)
    quant = res.is_quantitative
    if callable(quant):
        quant = quant()
    if quant:
        return np.array([_to_float(x) for x in res.get_value_vector()], float)
    bits = res.get_truth_values_vector()
    out = np.zeros(smodel.nr_states, bool)
    out[np.asarray(list(bits), np.int64)] = True
    return out


# ----------------------------------------------------------------------------- comparison
def values_match(ours, theirs, *, atol: float = 1e-6, rtol: float = 1e-6):
    """(ok, message).  bool arrays compare exactly; floats: same infinities, finite values
    within ``atol + rtol*|theirs|``."""
    ours = np.asarray(ours)
    theirs = np.asarray(theirs)
    if ours.shape != theirs.shape:
        return False, f"shape {ours.shape} != {theirs.shape}"
    if theirs.dtype == np.bool_ or ours.dtype == np.bool_:
        if ours.dtype != theirs.dtype:
            return False, f"types differ: {ours.dtype} vs {theirs.dtype}"
        bad = np.flatnonzero(ours != theirs)
        if bad.size:
            return False, f"truth values differ at states {bad[:10].tolist()}"
        return True, ""
    ours = ours.astype(float)
    theirs = theirs.astype(float)
    inf_o, inf_t = np.isinf(ours), np.isinf(theirs)
    if (inf_o != inf_t).any():
        bad = np.flatnonzero(inf_o != inf_t)
        return False, (f"infinity pattern differs at states {bad[:10].tolist()}: "
                       f"ours {ours[bad[:5]].tolist()}, theirs {theirs[bad[:5]].tolist()}")
    fin = ~inf_t
    if np.isnan(ours[fin]).any():
        return False, f"nan at states {np.flatnonzero(np.isnan(ours) & fin)[:10].tolist()}"
    err = np.abs(ours[fin] - theirs[fin])
    tol = atol + rtol * np.abs(theirs[fin])
    if (err > tol).any():
        idx = np.flatnonzero(fin)[err > tol]
        return False, (f"values differ at states {idx[:10].tolist()}: ours "
                       f"{ours[idx[:5]].tolist()}, theirs {theirs[idx[:5]].tolist()}")
    return True, ""


def assert_values_match(ours, theirs, what: str = "", **kw):
    ok, msg = values_match(ours, theirs, **kw)
    assert ok, f"{what}: {msg}"


# ----------------------------------------------------------------------------- PRISM programs
def storm_program(path, constants: dict | None = None):
    """Parse a PRISM program and define ``constants`` (name -> value or expression text)."""
    import stormpy
    prog = stormpy.parse_prism_program(str(path))
    if constants:
        spec = ",".join(f"{k}={v}" for k, v in constants.items())
        prog = stormpy.io.instantiate_constants(prog, spec)[0]
    return prog


def storm_build_program(prog, *, valuations: bool = True):
    import stormpy
    opts = stormpy.BuilderOptions(build_full=True)
    if valuations:
        opts.set_build_state_valuations()
    opts.set_build_choice_labels(True)
    opts.set_build_all_labels()
    opts.set_build_all_reward_models()
    return stormpy.build_model(prog, options=opts)


def storm_program_to_drn(prog, path, *, valuations: bool = True):
    """Build ``prog`` fully in Storm (all labels and reward models) and export DRN."""
    import stormpy
    sm = storm_build_program(prog, valuations=valuations)
    stormpy.io.export_to_drn(sm, str(path))
    _name_unnamed_reward_model(path)
    return sm


def _name_unnamed_reward_model(path):
    """Storm writes an unnamed reward structure (PRISM ``rewards ... endrewards``) as the
    name line ``" "``, which mcadas's DRN reader reads as no reward model at all; call it
    ``default`` (``R=?`` still selects the first structure)."""
    path = Path(path)
    lines = path.read_text().split("\n")
    i = lines.index("@reward_models")
    names = lines[i + 1]
    if names.strip() == "" and names != "":
        lines[i + 1] = "default"
        path.write_text("\n".join(lines))

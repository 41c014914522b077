"""The PRISM builder's thin-level step (prism/_thin.py: a compiled step exploring several
thin breadth-first levels at once) against the general step (the reference, level by level):
the same model array for array -- state order, rows, probabilities, choices, action labels,
labels, rewards, valuations, warnings' counts -- and the same error messages, on programs
that exercise what the thin step compiles (linear atoms and values, closures, state-dependent
and zero probabilities, overlapping DTMC commands, synchronisation over three modules,
transition rewards, deadlocks, several initial states, wide packed states) and on QVBS
models with thousands of thin levels.  That the states are Storm's, state for state, is
checked in test_prism_storm.py (brp, firewire_dl, zeroconf_dl go through the thin step)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mcadas.errors import PrismError
from mcadas.prism import BuildInfo, build, builder, load_prism, parse_prism

from qvbs_util import QVBS

WALK = """dtmc
const int N = 1500;
module walk
  x : [0..N] init 0;
  [] x < N -> 0.5 : (x'=x+1) + 0.5 : (x'=max(0, x-1));
endmodule
label "top" = x = N;
"""

DTMC = """dtmc
const int N = 40;
formula done = x = N;
module a
  x : [0..N] init 0;
  b : bool init false;
  [] x < N & !b -> 0.5 : (x'=min(x+2, N)) + 0.5 : (b'=true);
  [] x < N & b -> (x'=x+1) & (b'=false);
  [] x < N & b -> x/N : (x'=x+1) + 1 - x/N : (b'=!b);
  [] x = 3 -> 0 : (x'=0) + 1 : (x'=4);
endmodule
rewards "r"
  [] b : 2;
  x > 5 : 1;
endrewards
label "end" = done;
"""

MDP = """mdp
module p
  s : [0..3] init 0;
  [go] s < 3 -> 0.3 : (s'=s+1) + 0.7 : (s'=0);
  [go] s = 1 -> (s'=3);
  [] s = 3 -> (s'=2);
endmodule
module q
  t : [0..5] init 0;
  [go] t < 5 -> (t'=t+1);
  [go] t = 5 -> (t'=0);
  [tick] t > 0 & t != 3 -> (t'=t-1);
endmodule
module r
  u : bool init false;
  k : [0..30] init 0;
  [go] true -> 0.5 : (u'=true) + 0.5 : (u'=false);
  [tick] u -> (u'=false);
  [] k < 30 & !u -> (k'=k+1);
endmodule
rewards "steps"
  [go] true : 1;
  [tick] s = 2 : 3;
  k > 3 : 0.5;
endrewards
"""

INIT = """dtmc
module m
  x : [0..300];
  y : [0..3];
  [] x < 300 -> 0.9 : (x'=x+1) + 0.1 : (y'=mod(y+1, 4));
endmodule
init x < 2 & y != 1 endinit
"""

# 60 bits of state in one word: keys as integers, not floats
WIDE = """dtmc
module m
  x : [0..1048575] init 0;
  y : [0..1048575] init 5;
  z : [0..1048575] init 0;
  [] x < 800 -> 0.5 : (x'=x+1) & (y'=y+3) + 0.5 : (z'=z+7) & (x'=x+1);
  [] x = 800 -> (x'=0) & (y'=0) & (z'=0);
endmodule
"""

# more than 63 bits: two words, the general step throughout
TWO_WORDS = WIDE.replace("module m", "module m\n  w : [0..16777215] init 0;")


def _both(text, consts=None, monkeypatch=None, **kw):
    """(thin build, general build, thin steps taken)."""
    prog = parse_prism(text) if isinstance(text, str) and "\n" in text else text
    calls = []
    real = builder._thin_step

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        monkeypatch.setattr(builder, "_thin_step", counting)
        i1 = BuildInfo()
        thin = build(prog, consts, info=i1, **kw)
        monkeypatch.setattr(builder, "THIN_MAX", 0)
        i2 = BuildInfo()
        general = build(prog, consts, info=i2, **kw)
        monkeypatch.undo()
    return thin, general, len(calls), (i1, i2)


def _assert_same(a, b, infos):
    assert (a.n_states, a.n_choices, a.n_transitions) == (b.n_states, b.n_choices,
                                                          b.n_transitions)
    A, B = a.transitions, b.transitions
    assert np.array_equal(A.indptr, B.indptr)
    assert np.array_equal(A.indices, B.indices)
    assert np.array_equal(A.data, B.data)          # bit for bit: same multiplication order
    assert np.array_equal(a.initial_states, b.initial_states)
    assert sorted(a.labels) == sorted(b.labels)
    for k in a.labels:
        assert np.array_equal(a.labels[k], b.labels[k]), k
    assert sorted(a.rewards) == sorted(b.rewards)
    for k in a.rewards:
        for x, y in ((a.rewards[k].state, b.rewards[k].state),
                     (a.rewards[k].action, b.rewards[k].action)):
            assert (x is None and y is None) or np.array_equal(x, y), k
    if a.is_mdp:
        assert np.array_equal(a.group_starts, b.group_starts)
        if b.action_labels is None:
            assert a.action_labels is None
        else:
            assert list(a.action_labels) == list(b.action_labels)
    assert a.valuations.names == b.valuations.names
    for n in a.valuations.names:
        assert np.array_equal(a.valuations[n], b.valuations[n]), n
    i1, i2 = infos
    assert (i1.n_levels, i1.n_overlapping, i1.n_deadlocks) == \
        (i2.n_levels, i2.n_overlapping, i2.n_deadlocks)


@pytest.mark.parametrize("name", ["WALK", "DTMC", "MDP", "INIT", "WIDE"])
def test_thin_step_builds_the_general_steps_model(name, monkeypatch):
    a, b, steps, infos = _both(globals()[name], monkeypatch=monkeypatch)
    assert steps > 0, "the thin step was not used"
    _assert_same(a, b, infos)


def test_walk_is_explored_many_levels_per_step(monkeypatch):
    a, _, steps, infos = _both(WALK, monkeypatch=monkeypatch)
    # 1501 states, one per breadth-first level, every state's second successor known
    assert infos[1].n_levels == 1501 and a.n_states == 1501
    assert steps <= 1501 // builder.THIN_DEPTH + 2
    # the walk's order: level by level, x = 0, 1, 2, ...
    assert np.array_equal(a.valuations["x"], np.arange(1501))


def test_features_are_really_exercised(monkeypatch):
    _, _, _, infos = _both(DTMC, monkeypatch=monkeypatch)
    assert infos[0].n_overlapping > 0 and infos[0].n_deadlocks == 2    # x = N, b or not
    m, _, _, infos = _both(MDP, monkeypatch=monkeypatch)
    assert m.n_choices > m.n_states and set(m.action_labels) >= {"go", "tick", None}
    i, _, _, _ = _both(INIT, monkeypatch=monkeypatch)
    assert i.initial_states.size == 6


def test_two_word_states_use_the_general_step(monkeypatch):
    a, b, steps, infos = _both(TWO_WORDS, monkeypatch=monkeypatch)
    assert steps == 0
    _assert_same(a, b, infos)


ERRORS = {
    "range": """dtmc
module m
  x : [0..50] init 0;
  [] true -> (x'=x+1);
endmodule
""",
    "sum": """dtmc
module m
  x : [0..50] init 0;
  [] x != 30 -> (x'=min(x+1, 50));
  [] x = 30 -> 0.5 : (x'=1) + 0.4 : (x'=2);
endmodule
""",
    "state-sum": """dtmc
module m
  x : [0..50] init 0;
  [] x < 20 -> (x'=x+1);
  [] x >= 20 -> x/100 : (x'=x+1) + 0.7 : (x'=0);
endmodule
""",
    "negative": """dtmc
module m
  x : [0..50] init 0;
  [] x < 20 -> (x'=x+1);
  [] x >= 20 & x < 24 -> 0.5 : (x'=x+1) + 0.5 : (x'=0);
  [] x >= 24 -> (23-x) : (x'=0) + (x-22) : (x'=1);
endmodule
""",
    # [a] of module m can fail where n's [a] is never enabled: the general step evaluates
    # every enabled command, synchronised or not
    "solo": """mdp
module m
  x : [0..30] init 0;
  [] x < 30 -> (x'=x+1);
  [a] true -> (x'=x+1);
endmodule
module n
  y : [0..1] init 0;
  [a] y = 1 -> (y'=0);
endmodule
""",
}


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_errors_are_the_general_steps(name, monkeypatch):
    prog = parse_prism(ERRORS[name], source="model.pm")
    with pytest.raises(PrismError) as e1:
        build(prog)
    monkeypatch.setattr(builder, "THIN_MAX", 0)
    with pytest.raises(PrismError) as e2:
        build(prog)
    assert str(e1.value) == str(e2.value)
    assert "model.pm:" in str(e1.value) and "in state (" in str(e1.value)


def test_deadlock_error_is_the_general_steps(monkeypatch):
    prog = parse_prism(WALK.replace("[] x < N", "[] x < N - 100"), source="walk.pm")
    with pytest.raises(PrismError) as e1:
        build(prog, fix_deadlocks=False)
    monkeypatch.setattr(builder, "THIN_MAX", 0)
    with pytest.raises(PrismError) as e2:
        build(prog, fix_deadlocks=False)
    assert str(e1.value) == str(e2.value)
    assert "x=1400" in str(e1.value) and "deadlock" in str(e1.value)


QVBS_THIN = [
    ("dtmc/brp/brp.prism", {"N": 64, "MAX": 5}),              # 5,192 states, 383 levels
    ("mdp/firewire_dl/firewire_dl.prism", {"delay": 3, "deadline": 200}),
    ("mdp/zeroconf_dl/zeroconf_dl.prism", {"N": 1000, "K": 1, "reset": True,
                                           "deadline": 10}),
    ("mdp/csma/csma.2-2.prism", {}),
    ("dtmc/crowds/crowds.prism", {"TotalRuns": 3, "CrowdSize": 5}),
]


@pytest.mark.parametrize("rel,consts", QVBS_THIN, ids=[r.split("/")[1] for r, _ in QVBS_THIN])
def test_qvbs_thin_models_as_the_general_step(rel, consts, monkeypatch):
    path = QVBS / rel
    if not path.exists():
        pytest.skip(f"QVBS sources not found at {QVBS}")
    prog = parse_prism(path.read_text(), source=str(path))
    a, b, steps, infos = _both(prog, consts, monkeypatch=monkeypatch)
    assert steps > 0
    _assert_same(a, b, infos)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # the models' deadlock warnings
        assert load_prism(path, consts).n_states == a.n_states


# ----------------------------------------------------------------------------- speculation
# Levels that repeat with a shift (brp's: every 12 levels the same states with i up by 2)
# are guessed many at a time (_thin.predict) and checked in one expansion
# (builder._spec_step): only the prefix of the guess that breadth-first exploration finds
# is kept.


def _periodic(seed, n_max=300):
    """A program whose levels repeat with a shift (a counter x advanced once per cycle of
    c) and random events that break the pattern: thresholds (atoms changing truth value),
    jumps to constants (merging with known states), jumps ahead, steps back."""
    import random
    r = random.Random(seed)
    C, N = r.randint(2, 5), r.randint(100, n_max)
    lines = [r.choice(["dtmc", "mdp"]), "module m", f"  x : [0..{N}] init 0;",
             f"  c : [0..{C - 1}] init 0;", "  y : [0..3] init 0;"]
    lines += [f"  [] c={k} -> (c'={k + 1});" for k in range(C - 1)]
    lines.append(f"  [] c={C - 1} & x<{N} -> (c'=0) & (x'=x+1);")
    for _ in range(r.randint(1, 4)):
        k, a, p = r.randrange(C), r.randrange(N), r.choice([0.5, 0.25, 0.9])
        kind = r.randrange(4)
        if kind == 0:
            lines.append(f"  [] c={k} & x>={a} & y<3 -> {p}:(y'=y+1) + {1 - p}:"
                         f"(c'={r.randrange(C)});")
        elif kind == 1:
            lines.append(f"  [] c={k} & y=0 & x<{a} -> {p}:(x'={r.randrange(N)}) + {1 - p}:"
                         f"(y'=1);")
        elif kind == 2:
            b = r.randint(2, 40)
            lines.append(f"  [] c={k} & x<={N - b} & y={r.randrange(3)} -> (x'=x+{b}) & "
                         f"(y'=y+1);")
        else:
            b = r.randint(1, 30)
            lines.append(f"  [] c={k} & x>={b} & y>0 -> (x'=x-{b}) & (y'=y-1);")
    lines += ["endmodule", 'rewards "r"', "  [] c=0 : 1;", "  y>1 : 2;", "endrewards",
              f'label "end" = x={N};']
    return "\n".join(lines) + "\n"


def _spec_outcomes(monkeypatch):
    """Record (levels kept, levels guessed) of every speculative step."""
    out = []
    real = builder._spec_step

    def recording(*a, **k):
        r = real(*a, **k)
        out.append(None if r is None else (r[2], r[3]))
        return r
    monkeypatch.setattr(builder, "_spec_step", recording)
    return out


def test_speculation_builds_the_general_steps_model(monkeypatch):
    used = 0
    for seed in range(10):
        out = _spec_outcomes(monkeypatch)
        a, b, _, infos = _both(_periodic(seed), monkeypatch=monkeypatch)
        _assert_same(a, b, infos)
        used += any(o is not None and o[0] > 0 for o in out)
    assert used >= 5, "speculation was hardly used"


def test_wrong_guesses_are_cut_to_their_right_prefix(monkeypatch):
    """Guesses spoiled on purpose (a level reversed, a state dropped, a state moved to the
    next level): the check keeps exactly the levels exploration finds, so the model is
    still the general step's -- with some guesses kept in part, some not at all."""
    rng = np.random.default_rng(1)
    real = builder.predict

    def spoiled(plan, hist, budget):
        g = real(plan, hist, budget)
        if g is None or len(g[4]) < 3:
            return g
        XA, keyA, d, K, ps = g
        XA, keyA, ps = XA.copy(), keyA.copy(), list(ps)
        q = int(rng.integers(len(ps) - 2))          # never the last level (``level``)
        lo = sum(ps[:q])
        hi = lo + ps[q]
        mode = int(rng.integers(3))
        if mode == 0:
            XA[lo:hi], keyA[lo:hi] = XA[lo:hi][::-1].copy(), keyA[lo:hi][::-1].copy()
        elif hi - lo >= 2 and mode == 1:
            XA, keyA = np.delete(XA, lo, axis=0), np.delete(keyA, lo)
            ps[q] -= 1
        elif hi - lo >= 2:
            ps[q] -= 1
            ps[q + 1] += 1
        return XA, keyA, d, K, ps
    kept = []
    for seed in range(12):
        out = _spec_outcomes(monkeypatch)
        monkeypatch.setattr(builder, "predict", spoiled)
        a, b, _, infos = _both(_periodic(seed), monkeypatch=monkeypatch)
        _assert_same(a, b, infos)
        kept += [o for o in out if o is not None]
    assert any(0 < j < k for j, k in kept), "no guess was kept in part"
    assert any(j == 0 for j, _ in kept), "no guess was refused"


def test_brp_levels_are_guessed(monkeypatch):
    path = QVBS / "dtmc/brp/brp.prism"
    if not path.exists():
        pytest.skip(f"QVBS sources not found at {QVBS}")
    out = _spec_outcomes(monkeypatch)
    a, b, _, infos = _both(parse_prism(path.read_text(), source=str(path)),
                           {"N": 64, "MAX": 3}, monkeypatch=monkeypatch)
    _assert_same(a, b, infos)
    assert a.n_states == 3526                  # brp's index.json (Storm)
    # most levels come from guesses that were right
    kept = sum(o[0] for o in out if o is not None)
    assert kept >= 0.5 * infos[1].n_levels, (kept, infos[1].n_levels)


# 53 bits of state: keys are integers, shifted as integers
WIDE_PERIODIC = """dtmc
module m
  x : [0..400] init 0;
  c : [0..2] init 0;
  w : [0..1099511627775] init 5;
  v : [0..3] init 0;
  [] c=0 -> (c'=1);
  [] c=1 -> (c'=2);
  [] c=2 & x<400 -> (c'=0) & (x'=x+1) & (w'=w+1000);
  [] c=1 & x>=200 & v<3 -> 0.5:(v'=v+1) + 0.5:(c'=0);
endmodule
"""


def test_wide_states_are_guessed_with_integer_keys(monkeypatch):
    out = _spec_outcomes(monkeypatch)
    a, b, _, infos = _both(WIDE_PERIODIC, monkeypatch=monkeypatch)
    _assert_same(a, b, infos)
    # x < 200: c = 0, 1, 2 (v = 0); x = 201..400: c x v = 12 each; x = 200: 11 (c = 0 with
    # v = 3 comes only from x - 1)
    assert a.n_states == 200 * 3 + 11 + 200 * 12
    assert any(o is not None and o[0] > 0 for o in out)

"""Reward-bounded path formulas (``F^{rew{"r"}<=k}``, ``U{"r"}>=B``, bound lists): syntax,
and the epoch-unfolding engine (:mod:`mcadas.engine.reward_bounded`) against values worked
out by hand on small DTMCs and MDPs (upper and lower bounds, state and action rewards,
zero-reward cycles and end components).  Storm as an oracle on random models:
``test_reward_bounded_storm.py``; the published QVBS results: ``test_prism_qvbs.py``."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

import mcadas
from mcadas.engine.reward_bounded import RewardDimension, reward_bounded_until_probabilities
from mcadas.errors import PropertyError, PropertySyntaxError, UnsupportedError
from mcadas.models import ModelBuilder, RewardModel
from mcadas.models.io import save_model
from mcadas.pctl import ast as A
from mcadas.pctl import parse_property
from mcadas.prism import build


# ------------------------------------------------------------------------------ syntax
@pytest.mark.parametrize("text, canonical", [
    # QVBS (Modest/JANI) form, Storm's three forms: the same node
    ('P=? [F^{rew{"t"}<=5} "g"]', 'P=? [F^{rew{"t"}<=5} "g"]'),
    ('P=? [F{"t"}<=5 "g"]', 'P=? [F^{rew{"t"}<=5} "g"]'),
    ('P=? [F rew{"t"}<=5 "g"]', 'P=? [F^{rew{"t"}<=5} "g"]'),
    ('P=? [F{rew{"t"}<=5} "g"]', 'P=? [F^{rew{"t"}<=5} "g"]'),
    ('P=? [F^{rew{"t"}<5} "g"]', 'P=? [F^{rew{"t"}<5} "g"]'),
    ('P=? [F^{rew{"t"}>=B} "g"]', 'P=? [F^{rew{"t"}>=B} "g"]'),
    ('P=? [F{"t"}>2 "g"]', 'P=? [F^{rew{"t"}>2} "g"]'),
    ('P=? [F{"t"}=2 "g"]', 'P=? [F^{rew{"t"}=2} "g"]'),
    ('P=? [F{"t"}[1,k] "g"]', 'P=? [F^{rew{"t"}[1, k]} "g"]'),
    ('P=? [a U{"t"}<=3 b]', 'P=? [a U^{rew{"t"}<=3} b]'),
    ('P=? [a U^{rew{2}<=3} b]', 'P=? [a U^{rew{2}<=3} b]'),
    ('P=? [G^{rew{"t"}<=3} a]', 'P=? [G^{rew{"t"}<=3} a]'),
    # lists: every bound at the same step; steps/time items are step bounds
    ('P=? [F{steps<=10, rew{"t"}<=5} "g"]', 'P=? [F^{steps<=10, rew{"t"}<=5} "g"]'),
    ('P=? [F^{time<=10, {"t"}>=2} "g"]', 'P=? [F^{steps<=10, rew{"t"}>=2} "g"]'),
    # Storm's list without braces
    ('P=? [F{"t"}<=3, {"e"}>=1 "g"]', 'P=? [F^{rew{"t"}<=3, rew{"e"}>=1} "g"]'),
    ('P=? [F<=3, rew{"e"}>=1 "g"]', 'P=? [F^{steps<=3, rew{"e"}>=1} "g"]'),
    ('P=? [a U{"t"}<=3, steps<=9 b]', 'P=? [a U^{rew{"t"}<=3, steps<=9} b]'),
    ('P=? [F^{steps<=4} "g"]', 'P=? [F<=4 "g"]'),
    ('P=? [F{<=4} "g"]', 'P=? [F<=4 "g"]'),
])
def test_reward_bound_syntax_round_trips(text, canonical):
    node = parse_property(text)
    assert str(node) == canonical
    assert parse_property(str(node)) == node


def test_reward_bound_nodes():
    b = parse_property('Pmax=? [F{"time"}<=deadline "done"]').path.bound
    assert b == A.RewardBound("time", A.StepBound(upper=A.Ident("deadline")))
    lst = parse_property('P=? [F{steps<=3, rew{"e"}>2} a]').path.bound
    assert lst == A.BoundList((A.StepBound(upper=A.IntLiteral(3)),
                               A.RewardBound("e", A.StepBound(lower=A.IntLiteral(2),
                                                              lower_strict=True))))
    # "rew" is an identifier everywhere else
    assert str(parse_property("P=? [F rew <= 3]")) == "P=? [F rew <= 3]"


@pytest.mark.parametrize("text, fragment", [
    ('P=? [X{"t"}<=3 a]', "takes no bound"),
    ('P=? [F{cost<=3} a]', "unknown bound 'cost'"),
    ('R=? [F{"t"}<=3 a]', "reward bounds go in P[...]"),
    ('P=? [F{rew{0}<=3} a]', "indices start at 1"),
])
def test_reward_bound_syntax_errors(text, fragment):
    with pytest.raises((PropertySyntaxError, UnsupportedError)) as e:
        parse_property(text)
    assert fragment in str(e.value)
    assert "column" in str(e.value)


# ------------------------------------------------------------------------------ DTMCs
def _coin():
    """Flip a fair coin until heads; every flip costs 1 (state reward of 'flip')."""
    b = ModelBuilder("dtmc")
    b.add_transition("flip", "flip", 0.5)
    b.add_transition("flip", "heads", 0.5)
    b.add_transition("heads", "heads", 1.0)
    b.set_state_reward("cost", "flip", 1.0)
    b.add_label("heads", ["heads"])
    return b.build()


# heads at step i (i >= 1) has probability 2^-i and costs exactly i
@pytest.mark.parametrize("window, expected", [
    ("<=3", 1 - Fraction(1, 8)),
    ("<3", 1 - Fraction(1, 4)),
    ("<=0", 0),
    (">=3", Fraction(1, 4)),             # sum_{i>=3} 2^-i
    (">3", Fraction(1, 8)),
    (">=0", 1),
    ("[2,3]", Fraction(1, 4) + Fraction(1, 8)),
    ("=2", Fraction(1, 4)),
    ("<=2.5", 1 - Fraction(1, 4)),       # natural-number rewards: <=2.5 is <=2
    (">=1.5", Fraction(1, 2)),           # and >=1.5 is >=2
])
def test_coin_upper_lower_and_interval_bounds(window, expected):
    r = mcadas.check(_coin(), f'P=? [F{{"cost"}}{window} "heads"]')
    assert r.value == pytest.approx(float(expected), abs=1e-12)
    assert r.value_lower <= float(expected) + 1e-12 and r.value_upper >= float(expected) - 1e-12


def test_coin_duals_and_lists():
    m = _coin()
    # G^{<=2} !heads: no heads while at most 2 was spent = 1 - P(F^{<=2} heads)
    assert mcadas.check(m, 'P=? [G{"cost"}<=2 !"heads"]').value == pytest.approx(0.25)
    # heads at a step i with 2 <= i (reward) and i <= 3 (steps): 1/4 + 1/8
    assert mcadas.check(m, 'P=? [F{steps<=3, rew{"cost"}>=2} "heads"]').value == \
        pytest.approx(0.375)
    # two bounds on the same reward: [2, 5] -> 1/4 + 1/8 + 1/16 + 1/32
    assert mcadas.check(m, 'P=? [F{rew{"cost"}>=2, rew{"cost"}<=5} "heads"]').value == \
        pytest.approx(15 / 32)


def _loops():
    """Zero-reward cycles and a zero-reward trap.  a -> b; b -> a (1/4), c (1/2), trap
    (1/4); c pays 1 on leaving: goal (1/2), a (1/2); trap <-> trap2 forever, reward 0.

    From a, c is reached before the trap with probability (1/2)/(3/4) = 2/3, so goal is
    entered after exactly j payments with probability (2/3 * 1/2)^j = 3^-j."""
    b = ModelBuilder("dtmc")
    b.add_transition("a", "b", 1.0)
    b.add_transition("b", "a", 0.25)
    b.add_transition("b", "c", 0.5)
    b.add_transition("b", "trap", 0.25)
    b.add_transition("c", "goal", 0.5)
    b.add_transition("c", "a", 0.5)
    b.add_transition("trap", "trap2", 1.0)
    b.add_transition("trap2", "trap", 1.0)
    b.add_transition("goal", "goal", 1.0)
    b.set_state_reward("r", "c", 1.0)
    b.add_label("goal", ["goal"])
    b.add_label("b", ["b"])
    b.add_label("c", ["c"])
    return b.build(initial="a")


@pytest.mark.parametrize("window, expected", [
    ("<=1", Fraction(1, 3)),
    ("<=2", Fraction(1, 3) + Fraction(1, 9)),
    ("<=5", (1 - Fraction(1, 3 ** 5)) / 2),
    (">=2", Fraction(1, 6)),             # sum_{j>=2} 3^-j
    (">=4", Fraction(1, 54)),
    ("[2,3]", Fraction(1, 9) + Fraction(1, 27)),
])
def test_zero_reward_cycles_and_trap(window, expected):
    m = _loops()
    r = mcadas.check(m, f'P=? [F{{"r"}}{window} "goal"]')
    assert "linear (factored once)" in r.method      # a cyclic zero-reward part
    assert r.value == pytest.approx(float(expected), rel=1e-9)
    assert r.value_lower - 1e-12 <= float(expected) <= r.value_upper + 1e-12
    if window == "<=1":
        # from c the payment is made at once: goal with 1/2; c -> a needs a second one
        assert r.values[np.flatnonzero(m.labels["c"])[0]] == pytest.approx(0.5)


def test_until_with_a_left_operand():
    m = _loops()
    c = np.flatnonzero(m.labels["c"])[0]
    # !b U goal: every path from a passes b (0); from c only c -> goal counts (1/2)
    r = mcadas.check(m, 'P=? [!"b" U{"r"}<=3 "goal"]')
    assert r.value == 0.0
    assert r.values[c] == pytest.approx(0.5)
    # the same with a lower bound: c -> goal pays 1 >= 1, and nothing else counts
    assert mcadas.check(m, 'P=? [!"b" U{"r"}>=1 "goal"]').values[c] == pytest.approx(0.5)
    assert mcadas.check(m, 'P=? [!"b" U{"r"}>=2 "goal"]').values[c] == 0.0


# ------------------------------------------------------------------------------ MDPs
_MDP = """
mdp
module m
  s : [0..1] init 0;   // 0: working, 1: goal
  [fast] s=0 -> 1/2 : (s'=1) + 1/2 : (s'=0);
  [slow] s=0 -> 1/4 : (s'=1) + 3/4 : (s'=0);
  [wait] s=0 -> true;
  [done] s=1 -> true;
endmodule
rewards "cost"
  [fast] true : 2;
  [slow] true : 1;
endrewards
label "goal" = s=1;
"""


def _mdp():
    return build(_MDP)


# V_k = max/min(fast: k>=2 ? 1/2 + 1/2 V_{k-2} : 0, slow: k>=1 ? 1/4 + 3/4 V_{k-1} : 0,
# wait: V_k (a zero-reward self-loop: an end component))
@pytest.mark.parametrize("k, vmax", [(0, 0), (1, Fraction(1, 4)), (2, Fraction(1, 2)),
                                     (3, Fraction(5, 8)), (4, Fraction(3, 4))])
def test_mdp_upper_bound_with_action_rewards_and_a_zero_reward_end_component(k, vmax):
    m = _mdp()
    r = mcadas.check(m, f'Pmax=? [F{{"cost"}}<={k} "goal"]')
    assert r.value == pytest.approx(float(vmax), abs=1e-12)
    # waiting forever is allowed: the minimum is 0 for every budget
    assert mcadas.check(m, f'Pmin=? [F{{"cost"}}<={k} "goal"]').value == 0.0


def test_mdp_minimum_without_waiting():
    m = build(_MDP.replace("  [wait] s=0 -> true;\n", ""))
    # W_k = min(fast: k>=2 ? 1/2 + 1/2 W_{k-2} : 0, slow: k>=1 ? 1/4 + 3/4 W_{k-1} : 0)
    want = {1: 0, 2: Fraction(1, 4), 3: Fraction(7, 16), 4: Fraction(37, 64)}
    for k, w in want.items():
        assert mcadas.check(m, f'Pmin=? [F{{"cost"}}<={k} "goal"]').value == \
            pytest.approx(float(w), abs=1e-12), k


# N_n (reward n still needed): N_0 = Pmax(F goal) = 1; n > 0: max(fast: 1/2 [n<=2] +
# 1/2 N_{max(0,n-2)}, slow: 1/4 [n<=1] + 3/4 N_{n-1}); entering goal too early counts 0
@pytest.mark.parametrize("n, vmax", [(1, 1), (2, 1), (3, Fraction(3, 4)),
                                     (4, Fraction(9, 16))])
def test_mdp_lower_bound(n, vmax):
    m = _mdp()
    r = mcadas.check(m, f'Pmax=? [F{{"cost"}}>={n} "goal"]')
    assert r.value == pytest.approx(float(vmax), abs=1e-6)
    assert r.value_lower <= float(vmax) + 1e-12 <= r.value_upper + 2e-12
    assert mcadas.check(m, f'Pmin=? [F{{"cost"}}>={n} "goal"]').value == 0.0


def test_mdp_lower_bound_zero_reward_end_component_on_a_goal_state():
    """goal can idle for free or pay 1 and stay: Pmin(F goal) = 1, but the minimiser
    idles in goal before the reward reaches 2 (Pmin = 0); the maximiser pays (Pmax = 1)."""
    m = build("""
mdp
module m
  s : [0..1] init 0;
  [go] s=0 -> (s'=1);
  [idle] s=1 -> true;
  [pay] s=1 -> true;
endmodule
rewards "r"
  [go] true : 1;
  [pay] true : 1;
endrewards
""")
    assert mcadas.check(m, "Pmin=? [F s=1]").value == 1.0
    assert mcadas.check(m, 'Pmin=? [F{"r"}>=2 s=1]').value == 0.0
    assert mcadas.check(m, 'Pmax=? [F{"r"}>=2 s=1]').value == 1.0
    assert mcadas.check(m, 'Pmax=? [F{"r"}>=5 s=1]').value == 1.0


def test_state_and_action_rewards_add_up():
    # the coin as an MDP: state reward 1 on flip plus action reward 1: each flip costs 2
    m = build("""
mdp
module m
  s : [0..1] init 0;
  [flip] s=0 -> 1/2 : (s'=1) + 1/2 : (s'=0);
  [stop] s=1 -> true;
endmodule
rewards "c"
  s=0 : 1;
  [flip] true : 1;
endrewards
""")
    assert mcadas.check(m, 'Pmax=? [F{"c"}<=5 s=1]').value == pytest.approx(0.75)
    assert mcadas.check(m, 'Pmin=? [F{"c"}>=6 s=1]').value == pytest.approx(0.25)


# ------------------------------------------------------------------------------ engine
def test_engine_is_formula_free_and_reports_epochs():
    m = _coin()
    cost = m.rewards["cost"].per_row(m.row_state)
    r = reward_bounded_until_probabilities(m, np.ones(2, bool), np.array([False, True]),
                                           [RewardDimension(cost, "upper", 10)])
    assert r.values[0] == pytest.approx(1 - 2 ** -10)
    assert str(r.accuracy) in ("exact", "bounded")
    assert any("11 epochs" in n for n in r.notes)


def test_rewards_divided_by_their_gcd():
    # rewards 3 and 6, bound 7: the same as rewards 1 and 2, bound 2 (3 epochs, not 8)
    b = ModelBuilder("dtmc")
    b.add_transition(0, 0, 0.5)
    b.add_transition(0, 1, 0.5)
    b.add_transition(1, 1, 1.0)
    m = b.build()
    r = reward_bounded_until_probabilities(m, np.ones(2, bool), np.array([False, True]),
                                           [RewardDimension(np.array([3.0, 6.0]), "upper", 7)])
    assert r.values[0] == pytest.approx(0.75)
    assert any("3 epochs" in n for n in r.notes)


def test_bounds_bracket_the_value():
    r = mcadas.check(_mdp(), 'Pmax=? [F{"cost"}>=4 "goal"]')
    assert r.value_lower <= 9 / 16 <= r.value_upper
    assert r.value_upper - r.value_lower <= 1e-5


# ------------------------------------------------------------------------------ refusals
def test_non_integer_rewards_are_refused():
    b = ModelBuilder("dtmc")
    b.add_transition(0, 1, 1.0)
    b.add_transition(1, 1, 1.0)
    b.set_state_reward("r", 0, 0.5)
    with pytest.raises(UnsupportedError, match="natural-number rewards; .* 0.5 at state 0"):
        mcadas.check(b.build(), 'P=? [F{"r"}<=1 true]')


def test_negative_rewards_are_refused():
    b = ModelBuilder("dtmc")
    b.add_transition(0, 1, 1.0)
    b.add_transition(1, 1, 1.0)
    b.set_state_reward("r", 0, -1.0)
    with pytest.raises(UnsupportedError, match="negative rewards"):
        mcadas.check(b.build(), 'P=? [F{"r"}<=1 true]')


@pytest.mark.parametrize("text, fragment", [
    ('P=? [F{"cost"}<0 "heads"]', "admits no path"),
    ('P=? [F{"cost"}[3,2] "heads"]', "admits no path"),
    ('P=? [F{"nope"}<=2 "heads"]', "unknown reward structure 'nope'"),
    ('P=? [F{steps<=2.5, rew{"cost"}<=2} "heads"]', "must be an integer"),
    ('P=? [F{"cost"}<=true "heads"]', "must be a number"),
])
def test_bad_bounds(text, fragment):
    with pytest.raises((PropertyError, UnsupportedError)) as e:
        mcadas.check(_coin(), text)
    assert fragment in str(e.value)


def test_reward_bounds_where_they_are_not_supported():
    m = _coin()
    with pytest.raises(UnsupportedError, match="not supported in the goal"):
        mcadas.check(m, 'P=? [F{"cost"}<=2 "heads" || F "heads"]')
    with pytest.raises(UnsupportedError, match="multi"):
        mcadas.check(m, 'multi(P>=0.5 [F{"cost"}<=2 "heads"], P>=0.5 [F "heads"])')


def test_cli_error_names_file_line_and_column(tmp_path, capsys):
    from mcadas.cli import main
    b = ModelBuilder("dtmc")
    b.add_transition(0, 1, 1.0)
    b.add_transition(1, 1, 1.0)
    b.set_state_reward("r", 0, 0.5)
    b.add_label("end", [1])
    model = tmp_path / "m.drn"
    save_model(b.build(), model)
    props = tmp_path / "p.props"
    props.write_text('P=? [F "end"]\n  P=? [F{"r"}<=1 "end"]\n')
    assert main(["check", str(model), str(props)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"{props}:2:3:" in err[0] and "natural-number rewards" in err[0]


# ------------------------------------------------------------------------------ random models
# An independent oracle: the model unfolded with the accumulated reward in the state (each
# dimension's counter capped at limit + 1 for an upper bound -- "over" -- and at the limit
# for a lower one), where a reward-bounded until is a plain until, checked by the unbounded
# engine.
def _unfold(model, dims):
    """(product model, index of (s, 0...0) per s, counter satisfied per product state)."""
    from itertools import product as cartesian

    from mcadas.models import Dtmc, Mdp

    caps = [lim + 1 if kind == "upper" else lim for _, kind, lim in dims]
    combos = list(cartesian(*[range(c + 1) for c in caps]))
    pos = {c: i for i, c in enumerate(combos)}
    K, n = len(combos), model.n_states
    P = model.transitions.tocoo()
    ok = np.array([all((c[d] <= lim) if kind == "upper" else (c[d] >= lim)
                       for d, (_, kind, lim) in enumerate(dims)) for c in combos])
    rows, cols, probs, row_state = [], [], [], []
    for s in range(n):
        for k, c in enumerate(combos):
            for j in range(model.group_starts[s], model.group_starts[s + 1]):
                nxt = tuple(min(c[d] + int(dims[d][0][j]), caps[d]) for d in range(len(dims)))
                r = len(row_state)
                sel = P.row == j
                rows += [r] * int(sel.sum())
                cols += (P.col[sel] * K + pos[nxt]).tolist()
                probs += P.data[sel].tolist()
                row_state.append(s * K + k)
    N = n * K
    if model.is_mdp:
        prod = Mdp.from_arrays(N, row_state, rows, cols, probs, initial_states=[0])
    else:
        prod = Dtmc.from_arrays(N, [row_state[r] for r in rows], cols, probs,
                                initial_states=[0])
    return prod, np.arange(n) * K + pos[tuple(0 for _ in dims)], np.tile(ok, n)


def _oracle(model, phi, psi, dims, opt):
    prod, start, ok = _unfold(model, dims)
    K = prod.n_states // model.n_states
    res = mcadas.engine.until_probabilities(prod, np.repeat(phi, K), np.repeat(psi, K) & ok,
                                            opt=opt)
    return res.values[start]


def _doubled(seed, kind):
    from storm_util import random_model

    m = random_model(seed, kind, n_range=(2, 12)).model
    r = m.rewards["r"]
    return m.with_(rewards={"r": RewardModel(
        None if r.state is None else 2 * r.state, None if r.action is None else 2 * r.action)})


# (property, target, left operand, dimensions as (reward, kind, limit))
_SHAPES = [
    ('"a" U{"r"}<=4 "goal"', "a", "goal", [("r", "upper", 4)]),
    ('"a" U{"r"}>=3 "goal"', "a", "goal", [("r", "lower", 3)]),
    ('F{"r"}[2,5] "b"', None, "b", [("r", "lower", 2), ("r", "upper", 5)]),
    ('F{steps<=4, rew{"r"}>=2} "goal"', None, "goal", [("steps", "upper", 4),
                                                       ("r", "lower", 2)]),
    ('"a" U{steps>=2, rew{"r"}<3} "b"', "a", "b", [("steps", "lower", 2), ("r", "upper", 2)]),
]


@pytest.mark.parametrize("seed", range(15))
@pytest.mark.parametrize("kind", ["dtmc", "mdp"])
def test_random_models_against_the_unfolded_model(seed, kind):
    m = _doubled(seed, kind)
    rew = m.rewards["r"].per_row(m.row_state)
    ones = np.ones(m.n_choices)
    for text, left, right, spec in _SHAPES:
        dims = [(ones if name == "steps" else rew, kd, lim) for name, kd, lim in spec]
        phi = np.ones(m.n_states, bool) if left is None else m.labels[left]
        for o in (("min", "max") if kind == "mdp" else (None,)):
            r = mcadas.check(m, f"P{o or ''}=? [{text}]")
            want = _oracle(m, phi, m.labels[right], dims, o)
            assert np.allclose(r.values, want, atol=1e-6), (text, o, r.values, want)
            assert (r.lower <= want + 1e-6).all() and (r.upper >= want - 1e-6).all()
    # G is the dual of F: G{"r"}<=3 a = 1 - F{"r"}<=3 !a (the other optimum)
    for o, flip in ((("min", "max"), ("max", "min")) if kind == "mdp" else ((None, None),)):
        r = mcadas.check(m, f"P{o or ''}=? [G{{\"r\"}}<=3 \"a\"]")
        want = 1 - _oracle(m, np.ones(m.n_states, bool), ~m.labels["a"],
                           [(rew, "upper", 3)], flip)
        assert np.allclose(r.values, want, atol=1e-6)


# ------------------------------------------------------------------------------ schedulers
def _play(model, dims, phi, psi, sched):
    """The probability the scheduler achieves: the unfolded model restricted to its
    choices (a DTMC), plain until."""
    from itertools import product as cartesian

    from mcadas.models import Dtmc

    prod, start, ok = _unfold(model, dims)
    caps = [lim + 1 if kind == "upper" else lim for _, kind, lim in dims]
    combos = list(cartesian(*[range(cp + 1) for cp in caps]))
    K = len(combos)
    rows = []
    for s in range(model.n_states):
        for k, c in enumerate(combos):
            # a capped counter: the budget is exceeded / the lower bound is met
            acc = [10 ** 9 if c[d] == caps[d] else c[d] for d in range(len(dims))]
            rows.append(prod.group_starts[s * K + k] + sched.choice(s, acc))
    chain = Dtmc(prod.transitions[rows], initial_states=[0])
    return mcadas.engine.until_probabilities(chain, np.repeat(phi, K),
                                             np.repeat(psi, K) & ok).values[start]


@pytest.mark.parametrize("seed", range(10))
def test_schedulers_achieve_the_optimum(seed):
    from mcadas.models import EpochScheduler

    m = _doubled(seed, "mdp")
    rew = m.rewards["r"].per_row(m.row_state)
    ones = np.ones(m.n_choices)
    for text, left, right, spec in _SHAPES:
        dims = [(ones if name == "steps" else rew, kd, lim) for name, kd, lim in spec]
        phi = np.ones(m.n_states, bool) if left is None else m.labels[left]
        for o in ("min", "max"):
            r = mcadas.check(m, f"P{o}=? [{text}]", scheduler=True)
            if not isinstance(r.scheduler, EpochScheduler):     # a bound that never binds
                continue
            got = _play(m, [(d[0], d[1], d[2]) for d in dims if d[2] > 0 or d[1] == "upper"],
                        phi, m.labels[right], r.scheduler)
            assert np.allclose(got, r.values, atol=1e-6), (text, o, got, r.values)


def test_scheduler_of_the_job_mdp():
    m = _mdp()
    r = mcadas.check(m, 'Pmax=? [F{"cost"}<=3 "goal"]', scheduler=True)
    s = r.scheduler
    # budget 3: fast (choice 0) or slow (1) are both optimal (5/8); with 1 left only slow
    # gains; never wait (2), the zero-reward self-loop
    assert s.choice(0, [2]) == 1
    assert s.choice(0, [0]) in (0, 1)
    assert all(s.choice(0, [a]) != 2 for a in range(4))
    assert s.epoch([4]) is None and s.choice(0, [4]) == 0
    js = s.to_json()
    assert js["kind"] == "reward-epoch" and js["bounds"][0]["kind"] == "upper"
    assert len(js["epochs"]) == 4
    assert "EpochScheduler" in repr(s)
    # the minimiser waits
    r = mcadas.check(m, 'Pmin=? [F{"cost"}<=3 "goal"]', scheduler=True)
    assert r.scheduler.choice(0, [0]) == 2


def test_interval_models_refuse_reward_bounds():
    import scipy.sparse as sp

    from mcadas.models import IntervalDtmc

    lo = sp.csr_matrix(np.array([[0.2, 0.3], [0.0, 1.0]]))
    up = sp.csr_matrix(np.array([[0.7, 0.8], [0.0, 1.0]]))
    m = IntervalDtmc(lo, up, initial_states=[0], labels={"g": np.array([False, True])},
                     rewards={"r": RewardModel(np.array([1.0, 0.0]))})
    with pytest.raises(UnsupportedError, match="not supported in interval models"):
        mcadas.check(m, 'Pmax=? [F{"r"}<=2 "g"]')


def test_the_chosen_method_is_used_in_every_epoch():
    # plain value iteration gives no guarantee: the result says so
    r = mcadas.check(_loops(), 'P=? [F{"r"}<=3 "goal"]', method="value")
    assert str(r.accuracy) == "estimated"
    assert r.value == pytest.approx(float(Fraction(13, 27)), abs=1e-5)
    r = mcadas.check(_mdp(), 'Pmax=? [F{"cost"}<=3 "goal"]', method="interval")
    assert r.value == pytest.approx(0.625, abs=1e-5)
    assert r.value_lower <= 0.625 <= r.value_upper


def test_a_scheduler_too_large_is_refused(monkeypatch):
    import mcadas.engine.reward_bounded as rb

    monkeypatch.setattr(rb, "SCHEDULER_LIMIT", 10)
    with pytest.raises(UnsupportedError, match="a choice per state and epoch"):
        mcadas.check(_mdp(), 'Pmax=? [F{"cost"}<=9 "goal"]', scheduler=True)
    assert mcadas.check(_mdp(), 'Pmax=? [F{"cost"}<=9 "goal"]').value > 0.9


# ------------------------------------------------------------------------------ cyclic MDP parts
def _ring(n, seed=0):
    """A ring of n states, goal 0 and an absorbing fail state n: at every other state a free
    'walk' (+1 / -1 / stay, a tiny chance of failing: a slowly mixing zero-reward part) or a
    'jump' of cost 1 (forward by 1..5 with probability 1/2, fail with 1/20)."""
    from mcadas.models import Mdp

    rng = np.random.default_rng(seed)
    s = np.arange(1, n)
    k = s.size
    p, q = rng.uniform(0.1, 0.45, k), rng.uniform(0.1, 0.45, k)
    eps = rng.uniform(0, 1e-3, k)
    jump = np.minimum(s + rng.integers(1, 6, k), n) % n
    rs = np.concatenate([[0], np.repeat(s, 2), [n]])
    R = rs.size
    walk = 1 + 2 * np.arange(k)
    row = np.concatenate([[0], np.repeat(walk, 4), np.repeat(walk + 1, 3), [R - 1]])
    col = np.concatenate([[0], np.stack([(s + 1) % n, s - 1, np.full(k, n), s], 1).ravel(),
                          np.stack([jump, np.full(k, n), s], 1).ravel(), [n]])
    prob = np.concatenate([[1.0], np.stack([p, q, eps, 1 - p - q - eps], 1).ravel(),
                           np.tile([0.5, 0.05, 0.45], k), [1.0]])
    cost = np.zeros(R)
    cost[walk + 1] = 1
    goal = np.zeros(n + 1, bool)
    goal[0] = True
    return Mdp.from_arrays(n + 1, rs, row, col, prob, initial_states=[n // 2],
                           labels={"goal": goal}, rewards={"cost": RewardModel(action=cost)})


@pytest.mark.parametrize("opt", ["min", "max"])
def test_cyclic_mdp_part_by_policy_iteration_against_the_unfolded_model(opt):
    # the zero-reward part (the walks) is one cycle: every epoch is solved by policy
    # iteration on factored policies, certified by a bound on the steps within the part
    m = _ring(40)
    cost = m.rewards["cost"].per_row(m.row_state)
    r = mcadas.check(m, f'P{opt}=? [F{{"cost"}}<=6 "goal"]')
    assert "policy (factored per policy)" in r.method
    assert str(r.accuracy) == "bounded"
    prod, start, ok = _unfold(m, [(cost, "upper", 6)])
    K = prod.n_states // m.n_states
    want = mcadas.engine.until_probabilities(prod, np.ones(prod.n_states, bool),
                                             np.repeat(m.labels["goal"], K) & ok, opt=opt)
    assert np.allclose(r.values, want.values[start], atol=1e-6)
    # both are certified: the intervals overlap
    assert (r.lower <= want.upper[start]).all() and (r.upper >= want.lower[start]).all()
    assert (r.upper - r.lower).max() < 1e-6


# ------------------------------------------------------------------------------ progress
def test_progress_lines_of_the_epochs_when_asked(monkeypatch, capsys):
    import mcadas.progress

    monkeypatch.setattr(mcadas.progress, "LOG_INTERVAL", 0.0)   # a line per epoch
    r = mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]', progress="log")
    assert r.value == pytest.approx(float((1 - Fraction(1, 3 ** 5)) / 2), abs=1e-9)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("reward-bounded epochs: 1/6 epochs (17%), elapsed")
    assert [ln.split(":")[1].split()[0] for ln in lines[:6]] == \
        [f"{i}/6" for i in range(1, 7)]
    assert lines[-1].startswith("reward-bounded epochs: 6/6 epochs (100%), done in")
    # two reward-bounded operators: one phase each
    mcadas.check(_loops(), 'P=? [F{"r"}<=1 "goal"] + P=? [F{"r"}<=2 "goal"]', progress="log")
    err = capsys.readouterr().err
    assert "2/2 epochs (100%), done" in err and "3/3 epochs (100%), done" in err
    # the bar, redrawn in place on one line
    mcadas.check(_loops(), 'P=? [F{"r"}<=3 "goal"]', progress="bar")
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1 and "4/4 100.0%" in err


def test_no_progress_output_unless_asked(monkeypatch, capsys):
    import mcadas.progress

    mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]', progress="none")
    mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]', progress=False)
    # auto on a stream that is no terminal: log lines only for work of 10 s and more
    mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]')
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(mcadas.progress, "LOG_INTERVAL", 0.0)
    mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]', progress="none")
    assert capsys.readouterr().err == ""
    with pytest.raises(mcadas.errors.InvalidArgumentError, match="progress must be one of"):
        mcadas.check(_loops(), 'P=? [F{"r"}<=5 "goal"]', progress="loud")


def test_cli_progress_option(tmp_path, monkeypatch, capsys):
    import mcadas.progress
    from mcadas.cli import main

    path = tmp_path / "loops.npz"
    save_model(_loops(), path)
    prop = 'P=? [F{"r"}<=4 "goal"]'
    assert main(["check", str(path), prop]) == 0
    out = capsys.readouterr()
    assert out.err == "" and out.out.startswith(prop)
    monkeypatch.setattr(mcadas.progress, "LOG_INTERVAL", 0.0)
    assert main(["check", str(path), prop, "--progress", "log"]) == 0
    out = capsys.readouterr()
    assert out.err.splitlines()[-1].startswith("reward-bounded epochs: 5/5 epochs (100%)")
    assert out.out.startswith(prop)                  # the results stay on stdout
    assert main(["check", str(path), prop, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""

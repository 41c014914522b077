"""Conditional probabilities P(F goal | F condition) on DTMCs, without cancellation, and
the expected value at the first target state they are built from
(design/algorithms.md section 12)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import UnsupportedError
from ..models.model import Model
from . import graph
from ._common import assemble, check_mask, clip01
from .dispatch import solve_system
from .env import SolverEnv, resolve_env
from .probabilities import reachability_probabilities
from .result import Accuracy, NumericResult, weakest
from .system import make_system

__all__ = ["expected_terminal_values", "conditional_reachability"]


def expected_terminal_values(model: Model, target: np.ndarray, terminal: ArrayLike, *,
                             env: SolverEnv | None = None) -> NumericResult:
    """E[terminal(s_T)] where s_T is the first ``target`` state reached (0 if none), on a
    DTMC.  ``terminal`` gives the value of each target state (in [0, 1])."""
    env = resolve_env(env)
    target = check_mask(model, target, "target")
    can = graph.back_reach(model, target)
    maybe = can & ~target
    known = np.where(target, terminal, 0.0)
    system = make_system(model, maybe, known)
    out = solve_system(system, None, env, kind="prob")
    v, l, u = clip01(*assemble(model, maybe, known, out))
    return NumericResult(v, l, u, out.accuracy, out.method, out.iterations, None, out.notes)


def conditional_reachability(model: Model, goal: np.ndarray, condition: np.ndarray, *,
                             env: SolverEnv | None = None) -> NumericResult:
    """P(F goal | F condition) on a DTMC, without cancellation: three solves
    (design/algorithms.md section 12).  NaN where P(F condition) = 0 (undefined)."""
    if model.is_mdp:
        raise UnsupportedError("conditional probabilities on MDPs are not supported yet")
    goal = check_mask(model, goal, "goal")
    condition = check_mask(model, condition, "condition")
    ya = reachability_probabilities(model, goal, env=env)
    yb = reachability_probabilities(model, condition, env=env)
    term = np.where(goal & condition, 1.0, np.where(goal, yb.values, ya.values))
    tl = np.where(goal & condition, 1.0, np.where(goal, yb.lower, ya.lower))
    tu = np.where(goal & condition, 1.0, np.where(goal, yb.upper, ya.upper))
    both = expected_terminal_values(model, goal | condition, term, env=env)
    acc = both.accuracy
    if not np.array_equal(tl, tu):
        lo = expected_terminal_values(model, goal | condition, tl, env=env).lower
        hi = expected_terminal_values(model, goal | condition, tu, env=env).upper
        acc = Accuracy.BOUNDED if acc == Accuracy.EXACT else acc
    else:
        lo, hi = both.lower, both.upper
    acc = weakest(acc, ya.accuracy, yb.accuracy)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(yb.values > 0, both.values / yb.values, np.nan)
        l = np.where(yb.values > 0, lo / np.maximum(yb.upper, 1e-300), np.nan)
        u = np.where(yb.values > 0, hi / np.maximum(yb.lower, 1e-300), np.nan)
    v = np.clip(v, 0, 1)
    l = np.clip(l, 0, 1)
    u = np.clip(u, 0, 1)
    notes = () if (yb.values[model.initial_states] > 0).all() else (
        "the condition has probability 0 in an initial state: the value is undefined (nan)",)
    return NumericResult(v, l, u, acc, "conditional (" + both.method + ")",
                         ya.iterations + yb.iterations + both.iterations, None, notes)

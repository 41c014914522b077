"""Scheduler extraction: optimal choices completed on the qualitative states.

Every function returns plain integer arrays (a local choice per state) or a
:class:`~mcadas.models.StepScheduler`; optimality is decided with the one Bellman operator
on the whole model (:func:`mcadas.engine.system.full_bellman`).  Choices in states of value
1 (Pmax) or on the way to the target (Rmin) make progress along BFS layers, so no end
component traps the induced chain.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..models.scheduler import Scheduler, StepScheduler
from . import graph
from .system import Bellman, full_bellman

__all__ = ["progress_choice", "stay_choice", "stay_choice_rows", "optimal_rows",
           "until_scheduler", "step_scheduler", "compose_lower", "reward_scheduler",
           "total_max_scheduler", "Scheduler", "StepScheduler"]


def progress_choice(model, sources, allowed_rows, states):
    """For each state in ``states``, a local choice among ``allowed_rows`` that moves one
    BFS layer closer to ``sources`` (so the induced chain reaches them almost surely).
    Returns (choice per state, mask of states that got one)."""
    _, dist = graph.back_reach(model, sources, allowed_rows, distances=True)
    P = model.transitions
    big = np.iinfo(np.int64).max // 2
    d = np.where(dist < 0, big, dist)
    rowmin = np.minimum.reduceat(d[P.indices], P.indptr[:-1]) if P.nnz else np.zeros(0)
    rs = model.row_state
    good = allowed_rows & states[rs] & (rowmin == d[rs] - 1) & (d[rs] < big)
    first = graph.group_first(model, good)
    ok = first >= 0
    choice = np.where(ok, first - model.group_starts[:-1], 0)
    return choice, ok & states


def stay_choice(model, inside):
    """A local choice per state whose successors all stay in ``inside`` (0 if none)."""
    good = graph.row_all(model, inside)
    first = graph.group_first(model, good)
    return np.where(first >= 0, first - model.group_starts[:-1], 0)


def stay_choice_rows(model, inside, rows):
    """A local choice per state among ``rows`` whose successors stay in ``inside``."""
    good = graph.row_all(model, inside) & rows
    first = graph.group_first(model, good)
    return np.where(first >= 0, first - model.group_starts[:-1], 0)


def optimal_rows(model, values, opt, tol, rewards=None, allowed=None):
    """Rows whose one-step value is within ``tol`` of the best of their state (infinite
    values count as 0; rows outside ``allowed`` never qualify)."""
    bell = full_bellman(model, opt, rewards)
    q = bell.q(np.where(np.isinf(values), 0.0, values))
    if allowed is not None:
        q = np.where(allowed, q, np.inf if opt == "min" else -np.inf)
    good = bell.optimal_rows(q, bell.reduce(q), tol)
    return good if allowed is None else good & allowed


def until_scheduler(model, phi, psi, yes, no, maybe, values, out, system, opt, env):
    """Optimal choices for P(phi U psi) under ``opt`` (local index per state)."""
    n = model.n_states
    choice = np.zeros(n, np.int64)
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(values, initial=0)))
    if opt == "min":
        # maybe: an optimal row (no end components in maybe); no: stay in Prob0E
        if out.choice is not None and out.method == "acyclic":
            choice[system.states] = out.choice
        else:
            good = optimal_rows(model, values, opt, tol + 1e-12)
            first = graph.group_first(model, good)
            choice = np.where(maybe & (first >= 0), first - model.group_starts[:-1], choice)
        stay = stay_choice(model, no)
        choice = np.where(no, stay, choice)
        return choice
    # max: progress towards the target over optimal rows, so no end component traps us
    yes_sched, ok_yes = progress_choice(model, psi, graph.row_all(model, yes)
                                         & (phi & ~psi)[model.row_state], yes & ~psi)
    choice = np.where(ok_yes, yes_sched, choice)
    if maybe.any():
        if out.method == "acyclic" and out.choice is not None:
            # acyclic choices never pick a pure self-loop: they already make progress
            choice[system.states] = out.choice
        else:
            good = optimal_rows(model, values, "max", tol + 1e-12) & maybe[model.row_state]
            ch, ok = progress_choice(model, yes, good, maybe)
            if not ok[maybe].all():  # rounding left some state out: any optimal row
                first = graph.group_first(model, good)
                ch = np.where(ok, ch, np.where(first >= 0, first - model.group_starts[:-1],
                                               0))
            choice = np.where(maybe, ch, choice)
    return choice


def step_scheduler(model, system, decisions, k) -> StepScheduler:
    """decisions[j] is the choice with j+1 steps left; the scheduler plays, at step t,
    the decision with k - t steps left."""
    n = model.n_states
    full = []
    for ch in reversed(decisions):   # k steps left first
        c = np.zeros(n, np.int64)
        c[system.states] = ch
        full.append(c)
    if not full:
        return StepScheduler(0, np.zeros(n, np.int64), ())
    changes = []
    for a, b in zip(full[:-1], full[1:]):
        diff = np.flatnonzero(a != b)
        changes.append((diff, b[diff]))
    return StepScheduler(k, full[0], tuple(changes))


def compose_lower(model, pre, after, lower_steps):
    """Scheduler for U[a, b]: the ``a`` pre-steps (decisions computed backwards), then the
    bounded/unbounded part."""
    seq = list(reversed(pre))   # step 0 first
    if isinstance(after, StepScheduler):
        seq.extend(after.decisions())
        base = None
    else:
        base = after
    first = seq[0]
    changes = []
    for a, b in zip(seq[:-1], seq[1:]):
        d = np.flatnonzero(a != b)
        changes.append((d, b[d]))
    if base is not None:
        d = np.flatnonzero(seq[-1] != base.choices)
        changes.append((d, base.choices[d]))
    return StepScheduler(len(changes) + 1, first, tuple(changes))


def reward_scheduler(model, target, inf, maybe, values, out, system, opt, env, rewards,
                     allowed, pmin_choices: Callable[[], np.ndarray]):
    """Optimal choices for R[F target]; ``pmin_choices()`` gives a Pmin(F target) scheduler's
    choices (realising infinity under max: miss the target with positive probability)."""
    n = model.n_states
    choice = np.zeros(n, np.int64)
    vfin = np.where(np.isinf(values), 0.0, values)
    rs = model.row_state
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(vfin, initial=0)))
    good = optimal_rows(model, values, opt, tol + 1e-12, rewards, allowed)
    if opt == "min":
        ch, ok = progress_choice(model, target, good & maybe[rs], maybe)
        first = graph.group_first(model, good)
        ch = np.where(ok, ch, np.where(first >= 0, first - model.group_starts[:-1], 0))
        choice = np.where(maybe, ch, choice)
    else:
        first = graph.group_first(model, good)
        choice = np.where(maybe & (first >= 0), first - model.group_starts[:-1], choice)
        if inf.any():  # realise infinity: miss the target with positive probability
            choice = np.where(inf, pmin_choices(), choice)
    return choice


def total_max_scheduler(model, rewards, values, inf, maybe, system, work, new_id, lab,
                        sys_internal, out, env, in_pos, internal):
    """Optimal choices for Rmax [C] (see :func:`mcadas.engine.rewards.total_rewards`)."""
    n = model.n_states
    gs = model.group_starts
    rs = model.row_state
    choice = np.zeros(n, np.int64)
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(np.where(np.isinf(values), 0, values), initial=0)))
    first = graph.group_first(model, optimal_rows(model, values, "max", tol + 1e-12,
                                                   rewards))
    choice = np.where(maybe & (first >= 0), first - gs[:-1], choice)
    if inf.any():  # reach a positive end component and circle in it forever
        positive = rewards > 0
        ch, ok = progress_choice(model, in_pos, np.ones(model.n_choices, bool), inf & ~in_pos)
        choice = np.where(ok, ch, choice)
        # inside a positive MEC: states with a positive internal row play it; the others move
        # (over internal rows) towards such a state, so reward is collected infinitely often
        pos_first = graph.group_first(model, internal & positive)
        has_pos = in_pos & (pos_first >= 0)
        ch, ok = progress_choice(model, has_pos, internal, in_pos & ~has_pos)
        choice = np.where(has_pos, pos_first - gs[:-1], np.where(in_pos & ok, ch, choice))
    if lab is not None:
        # collapsed zero-reward end components: the quotient's best row decides
        wq = Bellman(work, "max").q(out.values)
        best = Bellman(work, "max").argopt(wq, tol=tol + 1e-12)
        best_row = work.gs[:-1] + best
        parent_row = work.rows[best_row]           # -1: stay forever
        mec_states = np.flatnonzero(lab >= 0)      # system-local ids
        qid = new_id[mec_states]
        chosen = parent_row[qid]
        orig_rows = np.where(chosen >= 0, system.rows[np.maximum(chosen, 0)], -1)
        owners = np.zeros(n, bool)
        exit_of = np.full(n, -1, np.int64)
        states_orig = system.states[mec_states]
        own = (orig_rows >= 0) & (rs[np.maximum(orig_rows, 0)] == states_orig)
        owners[states_orig[own]] = True
        exit_of[states_orig[own]] = orig_rows[own] - gs[states_orig[own]]
        internal_orig = np.zeros(model.n_choices, bool)
        internal_orig[system.rows[sys_internal]] = True
        in_mec = np.zeros(n, bool)
        in_mec[states_orig] = True
        ch, ok = progress_choice(model, owners, internal_orig, in_mec & ~owners)
        stay_first = graph.group_first(model, internal_orig)
        stay = np.where(stay_first >= 0, stay_first - gs[:-1], 0)
        choice = np.where(in_mec, np.where(owners, exit_of, np.where(ok, ch, stay)), choice)
    return choice

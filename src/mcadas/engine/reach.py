"""Formula-free entry points: everything the PCTL checker does, callable with numpy masks.

Each function fixes the qualitative states first (graph precomputation), builds the system
on the undecided states, solves it with the method chosen by the :class:`SolverEnv`, and
returns a :class:`NumericResult` whose ``accuracy`` says how far the numbers can be trusted.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, NumericalError, UnsupportedError
from ..models.scheduler import Scheduler, StepScheduler
from . import graph
from .env import NumericResult, SolverEnv, resolve_env
from .solvers import (UNIT_ROUNDOFF, acyclic_layers, acyclic_solve, baier_upper_bound,
                      certify, collapse_end_components, elimination_solve, evaluate_policy,
                      gauss_seidel, interval_iteration,
                      linear_solve, optimistic_value_iteration, policy_iteration, proper_policy,
                      value_iteration)
from .system import Bellman, System, make_system

__all__ = ["until_probabilities", "reachability_probabilities", "next_probabilities",
           "bounded_until_probabilities", "reachability_rewards", "cumulative_rewards",
           "instantaneous_rewards", "total_rewards", "steady_state_probabilities",
           "long_run_rewards", "row_rewards", "solve_system", "conditional_reachability",
           "expected_terminal_values", "reachability_probabilities_many"]


# ----------------------------------------------------------------------------- helpers
def _opt(model, opt):
    if not model.is_mdp:
        return None
    if opt not in ("min", "max"):
        raise UnsupportedError("an MDP query needs min or max (e.g. Pmin=? or Pmax=?): the "
                               "value depends on the scheduler")
    return opt


def _mask(model, m, what):
    m = np.asarray(m)
    if m.dtype != np.bool_ or m.shape != (model.n_states,):
        raise ModelError(f"{what} must be a boolean mask of length {model.n_states}")
    return m


def row_rewards(model, name: str | None = None) -> np.ndarray:
    """Expected reward of each row for a reward structure (the only one if ``name`` is
    None).  Negative rewards are rejected."""
    if not model.rewards:
        raise ModelError("the model has no reward structure")
    if name is None:
        if len(model.rewards) > 1 and "" not in model.rewards:
            raise ModelError(f"the model has several reward structures "
                             f"({', '.join(sorted(model.rewards))}); name one, e.g. "
                             f"R{{\"{sorted(model.rewards)[0]}\"}}=?")
        name = "" if "" in model.rewards else next(iter(model.rewards))
    if name not in model.rewards:
        from ..errors import UnknownNameError
        raise UnknownNameError(f"unknown reward structure {name!r}; the model has "
                               f"{', '.join(repr(k) for k in sorted(model.rewards)) or 'none'}",
                               name=name, known=sorted(model.rewards))
    r = model.rewards[name].per_row(model.row_state)
    if (r < 0).any():
        raise UnsupportedError(f"reward structure {name!r} has negative rewards")
    return r


def _progress_choice(model, sources, allowed_rows, states):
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


def _stay_choice(model, inside):
    """A local choice per state whose successors all stay in ``inside`` (0 if none)."""
    good = graph.row_all(model, inside)
    first = graph.group_first(model, good)
    return np.where(first >= 0, first - model.group_starts[:-1], 0)


class _Outcome:
    __slots__ = ("x", "l", "u", "accuracy", "method", "iterations", "choice", "notes")

    def __init__(self, x, l, u, accuracy, method, iterations=0, choice=None, notes=()):
        self.x, self.l, self.u = x, l, u
        self.accuracy, self.method, self.iterations = accuracy, method, iterations
        self.choice, self.notes = choice, tuple(notes)


#: largest cyclic MDP part that ``auto`` tries with policy iteration (sparse LU per step)
POLICY_ITERATION_LIMIT = 200_000


def solve_system(system: System, opt, env: SolverEnv, *, kind: str = "prob",
                 collapse_rows: np.ndarray | None = None, collapse: bool = False,
                 initial_choice: np.ndarray | None = None,
                 layers: np.ndarray | None = None) -> _Outcome:
    """Solve ``x = opt(A x + b)`` on a system with the configured method.

    ``kind`` is ``prob`` (values in [0, 1]; upper bound 1 for interval iteration) or
    ``reward`` (no a-priori bound: optimistic verification).  ``collapse`` asks for end
    components (among ``collapse_rows``) to be collapsed first: needed for Pmax and
    zero-reward Rmin.  ``initial_choice`` is a proper policy for policy iteration.
    """
    method = env.method
    m = system.m
    if m == 0:
        z = np.zeros(0)
        return _Outcome(z, z, z, "exact", "precomputation",
                        choice=np.zeros(0, np.int64))
    det = system.deterministic
    if method in ("auto", "acyclic", "topological"):
        if layers is None:
            layers = acyclic_layers(system)
        if layers is not None:
            x, choice = acyclic_solve(system, opt, layers)
            return _Outcome(x, x, x, "exact", "acyclic", int(layers.max()) + 1, choice)
        if method == "acyclic":
            raise UnsupportedError("the acyclic method needs a model whose only cycles are "
                                   "self-loops; this one has longer cycles (use "
                                   "method='topological' or 'auto')")
        if method == "topological":
            from .topological import topological_solve
            return topological_solve(system, opt, env, kind=kind, collapse=collapse,
                                     collapse_rows=collapse_rows)
    if det and method in ("auto", "linear", "elimination"):
        if method != "elimination":
            x, err = linear_solve(system, env)
            if err is not None:
                tol = env.precision * (np.abs(x) if env.relative else 1.0)
                if method == "linear" or (err <= np.maximum(tol, 0)).all():
                    acc = "bounded"
                    return _Outcome(x, x - err, x + err, acc, "linear", 1)
            if method == "linear":
                return _Outcome(x, x, x, "estimated", "linear", 1,
                                notes=("the error certificate of the linear solve failed "
                                       "(ill-conditioned system)",))
        if method == "elimination" or m <= env.elimination_limit:
            x = elimination_solve(system)
            rel = min(10.0 * float(m) ** 3 * UNIT_ROUNDOFF, 0.5)
            acc = "bounded"
            return _Outcome(x, x * (1 - rel), x * (1 + rel), acc, "elimination", m,
                            notes=("linear-solve certificate failed; used subtraction-free "
                                   "elimination",) if method == "auto" else ())
    elif method in ("linear", "elimination"):
        raise UnsupportedError(f"method {method!r} applies to DTMCs only; use 'interval', "
                               f"'policy' or 'value' on an MDP")
    if method == "auto" and not det and m <= POLICY_ITERATION_LIMIT:
        # cyclic MDP: policy iteration (few exact policy evaluations) and certified bounds;
        # interval iteration below is the fallback when the certificate fails
        try:
            out = solve_system(system, opt, env.with_(method="policy"), kind=kind,
                               collapse_rows=collapse_rows, collapse=collapse,
                               initial_choice=initial_choice)
        except NumericalError:
            out = None
        if out is not None and out.accuracy == "bounded":
            return out
    work, new_id = system, None
    if collapse and not det:
        work, new_id, label, _ = collapse_end_components(system, collapse_rows)
        if label is None:
            new_id = None

    def back(v):
        return v if new_id is None else v[new_id]

    if method in ("value", "gauss-seidel"):
        solver = value_iteration if method == "value" else gauss_seidel
        x, it = solver(work, opt, np.zeros(work.m), env)
        x = back(x)
        return _Outcome(x, x, x, "estimated", method, it,
                        notes=(f"plain {method} iteration: the stopping rule gives no "
                               "guarantee",))
    if method == "policy":
        ch0 = proper_policy(work) if initial_choice is None or new_id is not None \
            else initial_choice
        x, ch, it = policy_iteration(work, opt, ch0, env)
        bounds = certify(work, opt, x, env)
        if bounds is None:
            x = back(x)
            return _Outcome(x, x, x, "estimated", "policy", it,
                            notes=("policy iteration result could not be certified",))
        l, u = bounds
        return _Outcome(back(x), back(l), back(u), "bounded", "policy", it)
    # interval iteration (the sound default for cyclic MDPs and the DTMC fallback)
    if kind == "prob":
        l, u, it = interval_iteration(work, opt, np.zeros(work.m), np.ones(work.m), env)
        meth = "interval"
    elif method == "interval":
        # a-priori bound: Baier et al.'s for all schedulers (no end components), or the
        # bound of a proper policy for Rmin (positive-reward end components may remain)
        if opt == "min" and not work.deterministic:
            bound = baier_upper_bound(evaluate_policy(work, proper_policy(work)))
        else:
            bound = baier_upper_bound(work)
        l, u, it = interval_iteration(work, opt, np.zeros(work.m), np.full(work.m, bound),
                                      env)
        meth = "interval"
    else:
        l, u, it = optimistic_value_iteration(work, opt, env)
        meth = "interval (optimistic)"
    x = (l + u) / 2
    return _Outcome(back(x), back(l), back(u), "bounded", meth, it)


def _assemble(model, maybe, base, out: _Outcome):
    values = base.astype(float).copy()
    lower = values.copy()
    upper = values.copy()
    values[maybe] = out.x
    lower[maybe] = out.l
    upper[maybe] = out.u
    return values, lower, upper


def _clip01(v, l, u):
    return np.clip(v, 0, 1), np.clip(l, 0, 1), np.clip(u, 0, 1)


# ----------------------------------------------------------------------------- until
def until_probabilities(model, phi, psi, *, opt: str | None = None,
                        env: SolverEnv | None = None, scheduler: bool = False,
                        ) -> NumericResult:
    """P(phi U psi) per state; on an MDP the min or max over schedulers.

    >>> import numpy as np, scipy.sparse as sp
    >>> from mcadas.models import Dtmc
    >>> m = Dtmc(sp.csr_matrix(np.array([[0.5, 0.25, 0.25], [0, 1, 0], [0, 0, 1.]])),
    ...          initial_states=[0])
    >>> r = until_probabilities(m, np.ones(3, bool), np.array([False, True, False]))
    >>> float(r.values[0]), r.accuracy
    (0.5, 'exact')
    """
    env = resolve_env(env)
    opt = _opt(model, opt)
    phi = _mask(model, phi, "phi")
    psi = _mask(model, psi, "psi")
    if opt is None:
        no = graph.prob0(model, phi, psi)
        yes = graph.prob1(model, phi, psi, no)
    elif opt == "min":
        no = graph.prob0e(model, phi, psi)
        yes = graph.prob1a(model, phi, psi, no)
    else:
        no = graph.prob0a(model, phi, psi)
        yes = None
        if env.method in ("auto", "acyclic", "topological"):
            # Prob1E is a nested fixpoint (several BFS rounds); when the undecided part is
            # acyclic the backward pass is exact without it, so skip it
            maybe = ~(psi | no)
            system = make_system(model, maybe, psi.astype(float))
            layers = acyclic_layers(system)
            if layers is not None:
                yes = psi
                out = solve_system(system, opt, env, kind="prob", layers=layers)
        if yes is None:
            yes = graph.prob1e(model, phi, psi, no)
    if opt != "max" or yes is not psi:
        maybe = ~(yes | no)
        system = make_system(model, maybe, yes.astype(float))
        out = solve_system(system, opt, env, kind="prob", collapse=(opt == "max"))
    values, lower, upper = _clip01(*_assemble(model, maybe, yes, out))
    sched = None
    if scheduler and model.is_mdp:
        sched = Scheduler(_until_scheduler(model, phi, psi, yes, no, maybe, values, out,
                                           system, opt, env))
    return NumericResult(values, lower, upper, out.accuracy, out.method, out.iterations,
                         sched, out.notes)


def _full_bellman(model, opt, rewards=None) -> Bellman:
    """The Bellman operator on the whole model (scheduler extraction and one-step
    operators use the same operator as the solvers)."""
    n = model.n_states
    return Bellman(make_system(model, np.ones(n, bool), np.zeros(n), rewards), opt)


def _optimal_rows(model, values, opt, tol, rewards=None, allowed=None):
    """Rows whose one-step value is within ``tol`` of the best of their state (infinite
    values count as 0; rows outside ``allowed`` never qualify)."""
    bell = _full_bellman(model, opt, rewards)
    q = bell.q(np.where(np.isinf(values), 0.0, values))
    if allowed is not None:
        q = np.where(allowed, q, np.inf if opt == "min" else -np.inf)
    good = bell.optimal_rows(q, bell.reduce(q), tol)
    return good if allowed is None else good & allowed


def _until_scheduler(model, phi, psi, yes, no, maybe, values, out, system, opt, env):
    n = model.n_states
    choice = np.zeros(n, np.int64)
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(values, initial=0)))
    if opt == "min":
        # maybe: an optimal row (no end components in maybe); no: stay in Prob0E
        if out.choice is not None and out.method == "acyclic":
            choice[system.states] = out.choice
        else:
            good = _optimal_rows(model, values, opt, tol + 1e-12)
            first = graph.group_first(model, good)
            choice = np.where(maybe & (first >= 0), first - model.group_starts[:-1], choice)
        stay = _stay_choice(model, no)
        choice = np.where(no, stay, choice)
        return choice
    # max: progress towards the target over optimal rows, so no end component traps us
    yes_sched, ok_yes = _progress_choice(model, psi, graph.row_all(model, yes)
                                         & (phi & ~psi)[model.row_state], yes & ~psi)
    choice = np.where(ok_yes, yes_sched, choice)
    if maybe.any():
        if out.method == "acyclic" and out.choice is not None:
            # acyclic choices never pick a pure self-loop: they already make progress
            choice[system.states] = out.choice
        else:
            good = _optimal_rows(model, values, "max", tol + 1e-12) & maybe[model.row_state]
            ch, ok = _progress_choice(model, yes, good, maybe)
            if not ok[maybe].all():  # rounding left some state out: any optimal row
                first = graph.group_first(model, good)
                ch = np.where(ok, ch, np.where(first >= 0, first - model.group_starts[:-1],
                                               0))
            choice = np.where(maybe, ch, choice)
    return choice


def reachability_probabilities(model, target, **kw) -> NumericResult:
    """P(F target): :func:`until_probabilities` with phi = true."""
    return until_probabilities(model, np.ones(model.n_states, bool), target, **kw)


def next_probabilities(model, psi, *, opt=None, scheduler=False) -> NumericResult:
    """P(X psi): one step, exact."""
    opt = _opt(model, opt)
    psi = _mask(model, psi, "psi")
    bell = _full_bellman(model, opt)
    q = bell.q(psi.astype(float))
    v = bell.reduce(q)
    ch = bell.argopt(q, v)
    v = np.clip(v, 0, 1)
    return NumericResult(v, v, v, "exact", "one step", 1,
                         Scheduler(ch) if scheduler and model.is_mdp else None)


# ----------------------------------------------------------------------------- bounded
def _bounded_iterate(model, system, opt, k, x0, scheduler):
    """k applications of the Bellman operator on ``system`` from ``x0``, recording the
    step-dependent optimal choices (ties broken towards the previous choice)."""
    bell = Bellman(system, opt)
    x = x0.astype(float, copy=True)
    decisions = []
    prev = None
    for _ in range(k):
        q = bell.q(x)
        v = bell.reduce(q)
        if scheduler and bell.opt is not None:
            ch = bell.argopt(q, v, prefer=prev)
            decisions.append(ch)
            prev = ch
        x = v
    return x, decisions


def _step_scheduler(model, system, decisions, k):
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


def bounded_until_probabilities(model, phi, psi, k: int, *, opt=None, scheduler=False,
                                lower_steps: int = 0, env: SolverEnv | None = None,
                                ) -> NumericResult:
    """P(phi U[lower_steps, lower_steps + k] psi): ``psi`` within ``k`` steps after
    ``lower_steps`` steps of ``phi``.  ``k = None`` means unbounded after the lower bound
    (``U>=lower_steps``).  Exact (k matrix-vector products)."""
    opt = _opt(model, opt)
    phi = _mask(model, phi, "phi")
    psi = _mask(model, psi, "psi")
    if k is not None and k < 0:
        raise ModelError("step bound must be non-negative")
    n = model.n_states
    sched = None
    acc, meth, iters = "exact", "bounded", k or 0
    if k is None:
        res = until_probabilities(model, phi, psi, opt=opt, env=env, scheduler=scheduler)
        y = res.values
        lo, up = res.lower, res.upper
        acc, meth, iters = res.accuracy, res.method, res.iterations
        sched = res.scheduler
    else:
        maybe = phi & ~psi & ~graph.prob0(model, phi, psi)
        system = make_system(model, maybe, psi.astype(float))
        x, decisions = _bounded_iterate(model, system, opt, k, np.zeros(system.m),
                                        scheduler and model.is_mdp)
        y = psi.astype(float)
        y[maybe] = x
        lo = up = None
        if scheduler and model.is_mdp:
            sched = _step_scheduler(model, system, decisions, k)
    if lower_steps:
        # lower_steps more steps through phi states (values 0 outside phi)
        outside = ~phi
        full = make_system(model, np.ones(n, bool), np.zeros(n))
        fbell = Bellman(full, opt)
        pre = []
        for _ in range(lower_steps):
            q = fbell.q(y)
            v = fbell.reduce(q)
            if scheduler and model.is_mdp:
                pre.append(fbell.argopt(q, v))
            y = np.where(outside, 0.0, v)
            # the operator is monotone: the same steps carry the bounds of the unbounded
            # part (U>=k after an approximate solve)
            if lo is not None:
                lo = np.where(outside, 0.0, fbell(lo))
            if up is not None:
                up = np.where(outside, 0.0, fbell(up))
        if scheduler and model.is_mdp:
            sched = _compose_lower(model, pre, sched, lower_steps)
        acc = "exact" if acc == "exact" else acc
    y = np.clip(y, 0, 1)
    return NumericResult(y, y if lo is None else np.clip(lo, 0, 1),
                         y if up is None else np.clip(up, 0, 1), acc, meth, iters, sched)


def _compose_lower(model, pre, after, lower_steps):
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


# ----------------------------------------------------------------------------- rewards
def reachability_rewards(model, rewards, target, *, opt=None, env=None, scheduler=False
                         ) -> NumericResult:
    """Expected reward accumulated until reaching ``target`` (R[F target]).

    ``rewards`` is a per-row vector (see :func:`row_rewards`).  The value is infinite where
    the target is missed with positive probability (under the optimising scheduler).
    """
    env = resolve_env(env)
    opt = _opt(model, opt)
    target = _mask(model, target, "target")
    rewards = np.asarray(rewards, float)
    if rewards.shape != (model.n_choices,):
        raise ModelError(f"rewards must have one entry per choice ({model.n_choices})")
    if (rewards < 0).any():
        raise UnsupportedError("negative rewards are not supported")
    true = np.ones(model.n_states, bool)
    allowed = None
    if opt is None:
        finite = graph.prob1(model, true, target)
    elif opt == "max":
        finite = graph.prob1a(model, true, target)
    else:
        finite = graph.prob1e(model, true, target)
    inf = ~finite
    if opt == "min":
        allowed = graph.row_all(model, ~inf)
    # states of value exactly 0, decided from the graph (they would stall the relative
    # stopping criterion and are exact this way)
    zero = _zero_reward_states(model, rewards, target, finite, opt, allowed)
    maybe = finite & ~target & ~zero
    system = make_system(model, maybe, np.zeros(model.n_states), rewards, allowed)
    out = solve_system(system, opt, env, kind="reward", collapse=(opt == "min"),
                       collapse_rows=(system.b == 0) if opt == "min" else None)
    values, lower, upper = _assemble(model, maybe, np.zeros(model.n_states), out)
    values[inf] = lower[inf] = upper[inf] = np.inf
    sched = None
    if scheduler and model.is_mdp:
        sched = Scheduler(_reward_scheduler(model, target, inf, maybe | zero, values, out,
                                            system, opt, env, rewards, allowed))
    return NumericResult(values, lower, upper, out.accuracy, out.method, out.iterations,
                         sched, out.notes)


def _zero_reward_states(model, rewards, target, finite, opt, allowed):
    """Undecided states whose expected reward is 0: for P and Rmax, no positive-reward row
    can be reached before the target; for Rmin, the target can be reached almost surely
    through zero-reward rows (a Prob1E fixpoint restricted to those rows)."""
    rs = model.row_state
    undecided = finite & ~target
    if opt == "min":
        rows = allowed & (rewards == 0)
        U = finite.copy()
        while True:
            safe = graph.row_all(model, U) & rows & (undecided & U)[rs]
            R = graph.back_reach(model, target, safe) & finite
            if (R == U).all():
                break
            U = R & U
        return U & undecided
    pos = np.zeros(model.n_states, bool)
    pos[rs[rewards > 0]] = True
    can_pay = graph.back_reach(model, pos & undecided, undecided[rs])
    return undecided & ~can_pay


def _reward_scheduler(model, target, inf, maybe, values, out, system, opt, env, rewards,
                      allowed):
    n = model.n_states
    choice = np.zeros(n, np.int64)
    vfin = np.where(np.isinf(values), 0.0, values)
    rs = model.row_state
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(vfin, initial=0)))
    good = _optimal_rows(model, values, opt, tol + 1e-12, rewards, allowed)
    if opt == "min":
        ch, ok = _progress_choice(model, target, good & maybe[rs], maybe)
        first = graph.group_first(model, good)
        ch = np.where(ok, ch, np.where(first >= 0, first - model.group_starts[:-1], 0))
        choice = np.where(maybe, ch, choice)
    else:
        first = graph.group_first(model, good)
        choice = np.where(maybe & (first >= 0), first - model.group_starts[:-1], choice)
        if inf.any():  # realise infinity: miss the target with positive probability
            pm = until_probabilities(model, np.ones(n, bool), target, opt="min",
                                     env=env, scheduler=True)
            choice = np.where(inf, pm.scheduler.choices, choice)
    return choice


def cumulative_rewards(model, rewards, k: int, *, opt=None, scheduler=False
                       ) -> NumericResult:
    """Expected reward collected in the first ``k`` steps (R[C<=k]); exact."""
    opt = _opt(model, opt)
    n = model.n_states
    system = make_system(model, np.ones(n, bool), np.zeros(n), np.asarray(rewards, float))
    x, decisions = _bounded_iterate(model, system, opt, k, np.zeros(n),
                                    scheduler and model.is_mdp)
    sched = _step_scheduler(model, system, decisions, k) if scheduler and model.is_mdp \
        else None
    return NumericResult(x, x, x, "exact", "bounded", k, sched)


def instantaneous_rewards(model, state_rewards, k: int, *, opt=None, scheduler=False
                          ) -> NumericResult:
    """Expected state reward at step ``k`` (R[I=k]); exact."""
    opt = _opt(model, opt)
    n = model.n_states
    system = make_system(model, np.ones(n, bool), np.zeros(n))
    x, decisions = _bounded_iterate(model, system, opt, k, np.asarray(state_rewards, float),
                                    scheduler and model.is_mdp)
    sched = _step_scheduler(model, system, decisions, k) if scheduler and model.is_mdp \
        else None
    return NumericResult(x, x, x, "exact", "bounded", k, sched)


def total_rewards(model, rewards, *, opt=None, env=None, scheduler=False) -> NumericResult:
    """Expected total reward R[C] (possibly infinite)."""
    opt = _opt(model, opt)
    rewards = np.asarray(rewards, float)
    rs = model.row_state
    positive_rows = rewards > 0
    if opt == "max":
        return _total_rewards_max(model, rewards, resolve_env(env), scheduler)
    if opt is None:
        # states from which no reward can ever be collected
        pos_states = np.zeros(model.n_states, bool)
        pos_states[rs[positive_rows]] = True
        zero = ~graph.back_reach(model, pos_states)
    else:
        # greatest fixpoint: states that can avoid reward forever using zero-reward rows
        zero = np.ones(model.n_states, bool)
        while True:
            ok_rows = ~positive_rows & graph.row_all(model, zero)
            new = zero & graph.group_any(model, ok_rows)
            if (new == zero).all():
                break
            zero = new
    res = reachability_rewards(model, rewards, zero, opt=opt, env=env, scheduler=scheduler)
    if scheduler and model.is_mdp and opt == "min":
        stay = _stay_choice_rows(model, zero, ~positive_rows)
        ch = np.where(zero, stay, res.scheduler.choices)
        res = NumericResult(res.values, res.lower, res.upper, res.accuracy, res.method,
                            res.iterations, Scheduler(ch), res.notes)
    return res


def _total_rewards_max(model, rewards, env, scheduler):
    """Rmax [C].  Infinite where an end component with a positive internal reward can be
    reached (PRISM's computeTotalRewardsMax); elsewhere the zero-reward end components are
    collapsed, each with an extra "stay forever" row worth 0, and the quotient (which has no
    end component left) is solved as a reachability reward."""
    n = model.n_states
    rs = model.row_state
    positive = rewards > 0
    in_pos, internal = _positive_end_components(model, positive)
    inf = ~graph.prob0a(model, np.ones(n, bool), in_pos)
    pos_states = np.zeros(n, bool)
    pos_states[rs[positive]] = True
    zero = ~graph.back_reach(model, pos_states)
    maybe = ~inf & ~zero
    system = make_system(model, maybe, np.zeros(n), rewards)
    work, new_id, lab, sys_internal = collapse_end_components(system, stop_rows=True)
    out = solve_system(work, "max", env, kind="reward")
    back = (lambda v: v) if lab is None else (lambda v: v[new_id])
    res = _Outcome(back(out.x), back(out.l), back(out.u), out.accuracy, out.method,
                   out.iterations, None, out.notes)
    values, lower, upper = _assemble(model, maybe, np.zeros(n), res)
    values[inf] = lower[inf] = upper[inf] = np.inf
    sched = None
    if scheduler and model.is_mdp:
        sched = Scheduler(_total_max_scheduler(model, rewards, values, inf, maybe, system,
                                               work, new_id, lab, sys_internal, out, env,
                                               in_pos, internal))
    return NumericResult(values, lower, upper, out.accuracy, out.method, out.iterations,
                         sched, out.notes)


def _positive_end_components(model, positive_rows):
    """States of maximal end components with a positive-reward internal row, and the
    internal rows of all maximal end components."""
    rs = model.row_state
    label, internal = graph.maximal_end_components(model, np.ones(model.n_states, bool))
    pos_mec = np.zeros(max(int(label.max()) + 1, 1), bool)
    pos_mec[label[rs[internal & positive_rows]]] = True
    return (label >= 0) & pos_mec[np.maximum(label, 0)], internal


def _total_max_scheduler(model, rewards, values, inf, maybe, system, work, new_id, lab,
                         sys_internal, out, env, in_pos, internal):
    n = model.n_states
    gs = model.group_starts
    rs = model.row_state
    choice = np.zeros(n, np.int64)
    tol = 0.0 if out.accuracy == "exact" else 2 * env.precision * max(1.0, float(
        np.max(np.where(np.isinf(values), 0, values), initial=0)))
    first = graph.group_first(model, _optimal_rows(model, values, "max", tol + 1e-12,
                                                   rewards))
    choice = np.where(maybe & (first >= 0), first - gs[:-1], choice)
    if inf.any():  # reach a positive end component and circle in it forever
        positive = rewards > 0
        ch, ok = _progress_choice(model, in_pos, np.ones(model.n_choices, bool), inf & ~in_pos)
        choice = np.where(ok, ch, choice)
        # inside a positive MEC: states with a positive internal row play it; the others move
        # (over internal rows) towards such a state, so reward is collected infinitely often
        pos_first = graph.group_first(model, internal & positive)
        has_pos = in_pos & (pos_first >= 0)
        ch, ok = _progress_choice(model, has_pos, internal, in_pos & ~has_pos)
        choice = np.where(has_pos, pos_first - gs[:-1], np.where(in_pos & ok, ch, choice))
    if lab is not None:
        # collapsed zero-reward end components: the quotient's best row decides
        wq = Bellman(work, "max").q(out.x)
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
        ch, ok = _progress_choice(model, owners, internal_orig, in_mec & ~owners)
        stay_first = graph.group_first(model, internal_orig)
        stay = np.where(stay_first >= 0, stay_first - gs[:-1], 0)
        choice = np.where(in_mec, np.where(owners, exit_of, np.where(ok, ch, stay)), choice)
    return choice


def _stay_choice_rows(model, inside, rows):
    good = graph.row_all(model, inside) & rows
    first = graph.group_first(model, good)
    return np.where(first >= 0, first - model.group_starts[:-1], 0)


# ----------------------------------------------------------------------------- long run
def _stationary(model):
    """BSCC labels and the stationary distribution inside each BSCC (DTMC)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    lab = graph.bscc_labels(model)
    inb = lab >= 0
    idx = np.flatnonzero(inb)
    k = int(lab.max()) + 1 if idx.size else 0
    pi = np.zeros(model.n_states)
    if not idx.size:
        return lab, pi, k
    P = model.transitions[idx][:, idx]
    M = (sp.identity(idx.size, format="csr") - P).T.tolil()
    labs = lab[idx]
    first = np.unique(labs, return_index=True)[1]
    rhs = np.zeros(idx.size)
    M = M.tocsr()
    # replace the first equation of each BSCC by its normalisation sum(pi) = 1
    keep = np.ones(idx.size, bool)
    keep[first] = False
    rows_keep = M[np.flatnonzero(keep)].tocoo()
    norm_rows = first[labs]
    rr = np.concatenate([np.flatnonzero(keep)[rows_keep.row], norm_rows])
    cc = np.concatenate([rows_keep.col, np.arange(idx.size)])
    vv = np.concatenate([rows_keep.data, np.ones(idx.size)])
    A = sp.csc_matrix((vv, (rr, cc)), shape=(idx.size, idx.size))
    rhs[first] = 1.0
    x = spla.splu(A).solve(rhs)
    pi[idx] = np.clip(x, 0, None)
    return lab, pi, k


def _long_run(model, state_values, env):
    if model.is_mdp:
        raise UnsupportedError("long-run (S) properties are supported on DTMCs only")
    lab, pi, k = _stationary(model)
    inb = lab >= 0
    per_bscc = np.bincount(lab[inb], weights=(pi * state_values)[inb], minlength=k)
    known = np.zeros(model.n_states)
    known[inb] = per_bscc[lab[inb]]
    maybe = ~inb
    # the transient part averages the BSCC values, so it lies in [0, max]: scale by a power
    # of two (exact) so that the probability solvers' a-priori bounds [0, 1] hold
    top = float(known.max(initial=0.0))
    scale = 2.0 ** np.ceil(np.log2(top)) if top > 1.0 else 1.0
    env = resolve_env(env)
    if scale > 1.0 and not env.relative:
        env = env.with_(precision=max(env.precision / scale, 1e-14))
    system = make_system(model, maybe, known / scale)
    out = solve_system(system, None, env, kind="prob")
    v, l, u = _assemble(model, maybe, known / scale, out)
    return (v * scale, l * scale, u * scale), out


def steady_state_probabilities(model, phi, *, env=None) -> NumericResult:
    """Long-run probability of being in ``phi`` (S=? [phi]) on a DTMC."""
    phi = _mask(model, phi, "phi")
    (v, l, u), out = _long_run(model, phi.astype(float), env)
    # the stationary distributions come from a direct solve; the transient part carries
    # the accuracy of its method
    return NumericResult(np.clip(v, 0, 1), np.clip(l, 0, 1), np.clip(u, 0, 1), out.accuracy,
                         f"bscc + {out.method}", out.iterations)


def long_run_rewards(model, rewards, *, env=None) -> NumericResult:
    """Long-run average reward (R=? [S]) on a DTMC, per-row (= per-state) rewards."""
    (v, l, u), out = _long_run(model, np.asarray(rewards, float), env)
    return NumericResult(v, l, u, out.accuracy, f"bscc + {out.method}", out.iterations)


# ----------------------------------------------------------------------------- conditional
def expected_terminal_values(model, target, terminal, *, env=None) -> NumericResult:
    """E[terminal(s_T)] where s_T is the first ``target`` state reached (0 if none), on a
    DTMC.  ``terminal`` gives the value of each target state (in [0, 1])."""
    env = resolve_env(env)
    target = _mask(model, target, "target")
    can = graph.back_reach(model, target)
    maybe = can & ~target
    known = np.where(target, terminal, 0.0)
    system = make_system(model, maybe, known)
    out = solve_system(system, None, env, kind="prob")
    v, l, u = _clip01(*_assemble(model, maybe, known, out))
    return NumericResult(v, l, u, out.accuracy, out.method, out.iterations, None, out.notes)


def conditional_reachability(model, goal, condition, *, env=None) -> NumericResult:
    """P(F goal | F condition) on a DTMC, without cancellation: three solves
    (design/algorithms.md section 12).  NaN where P(F condition) = 0 (undefined)."""
    if model.is_mdp:
        raise UnsupportedError("conditional probabilities on MDPs are not supported yet")
    goal = _mask(model, goal, "goal")
    condition = _mask(model, condition, "condition")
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
        acc = "bounded" if acc == "exact" else acc
    else:
        lo, hi = both.lower, both.upper
    from .env import weakest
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


# ----------------------------------------------------------------------------- batches
def reachability_probabilities_many(model, targets, *, opt=None) -> NumericResult | None:
    """P(F target_j) for several targets at once (``targets``: n x k boolean), exact, when
    the model's only cycles are self-loops (as in the ADAS models); ``None`` otherwise.

    One backward pass over the topological layers handles all k columns together (a sparse
    matrix times an n x k block per layer), so k deadlines cost little more than one.  No
    graph precomputation is needed on such models: a row that only loops on its state is
    worth 0 (staying forever never reaches the target), which is right for min and max.
    """
    opt = _opt(model, opt)
    targets = np.asarray(targets, bool)
    if targets.ndim != 2 or targets.shape[0] != model.n_states:
        raise ModelError("targets must be an n_states x k boolean array")
    n, k = targets.shape
    plan = model.__dict__.get("_acyclic_plan")
    if plan is None:
        system = make_system(model, np.ones(n, bool), np.zeros(n))
        layers = acyclic_layers(system)
        plan = False if layers is None else _layer_plan(system, layers)
        object.__setattr__(model, "_acyclic_plan", plan)
    if plan is False:
        return None
    Ap, den, rsp, bounds = plan
    X = np.zeros((n, k))
    reduce = None if opt is None else (np.maximum if opt == "max" else np.minimum)
    dead_all = den <= 0
    for a, b in bounds:
        with np.errstate(divide="ignore", invalid="ignore"):
            V = (Ap[a:b] @ X) / den[a:b, None]
        dead = dead_all[a:b]
        if dead.any():
            V[dead] = 0.0
        owners = rsp[a:b]
        starts = np.flatnonzero(np.concatenate([[True], owners[1:] != owners[:-1]]))
        states = owners[starts]
        red = V[starts] if reduce is None else reduce.reduceat(V, starts, axis=0)
        X[states] = np.where(targets[states], 1.0, red)
    X = np.where(targets, 1.0, np.clip(X, 0.0, 1.0))
    return NumericResult(X, X, X, "exact", "acyclic (batched)", len(bounds))


def _layer_plan(system: System, layers: np.ndarray):
    """Rows sorted by the layer of their state, with the self-loops removed (they are
    divided out through ``den``, the subtraction-free probability of leaving the state)."""
    import scipy.sparse as sp

    from .graph import nnz_rows

    A = system.A
    rs = system.row_state
    nr = nnz_rows(A)
    off = A.indices != rs[nr]
    Aoff = sp.csr_matrix((A.data[off], A.indices[off], np.concatenate(
        [[0], np.cumsum(np.bincount(nr[off], minlength=A.shape[0]))])), shape=A.shape)
    row_layer = layers[rs]
    order = np.argsort(row_layer, kind="stable")
    edges = np.searchsorted(row_layer[order], np.arange(int(layers.max(initial=-1)) + 2))
    bounds = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    return Aoff[order], system.offdiag[order], rs[order], bounds

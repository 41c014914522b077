"""Reward-bounded until: P(phi U psi) over the paths that reach psi at a step where the
reward accumulated so far lies within bounds (PCTL's ``F^{rew{"time"}<=k}``,
``U^{rew{"utility"}>=B}``, several bounds at once), on DTMCs and MDPs.

Epoch unfolding (as Storm's and Hartmanns et al.'s reward-bounded model checking): every
bound is a *dimension* with a counter, the reward budget left for an upper bound
(``acc <= k``: from ``k`` down; a negative budget fails) or the reward still needed for a
lower bound (``acc >= B``: from ``B`` down to 0, where it stays).  An *epoch* is a vector of
counters.  A row (choice) whose rewards are zero in every dimension that still counts stays
in its epoch; every other row moves the path to a strictly smaller epoch, already solved.  So
each epoch is one unbounded reachability problem on the zero-reward part of the model
(:func:`mcadas.engine.dispatch.solve_system`, the engine's one Bellman operator and sound
solvers) whose exits carry the values of lower epochs; the epochs are solved from the
smallest up (a Python loop over epochs, numpy over states and rows).  With one lower bound
the smallest epoch, 0, is the plain unbounded ``phi U psi``.

Soundness: each epoch is solved twice when the values it reads are not exact, once with the
exits' lower bounds and once with their upper bounds (the solution is monotone in them), so
the error bound of every epoch propagates into the next and the reported ``[lower, upper]``
contains the true value; each epoch is solved to the absolute precision
``precision * 1e-3 / epochs`` (a note says when the bounds at the initial states end up
wider than asked).

Rewards must be natural numbers (per row: the state reward plus the action reward of the
choice; PRISM's transition rewards are action rewards); all rewards of a dimension are divided
by their greatest common divisor first, which cuts the number of epochs.  An optimal MDP
scheduler needs the epoch (the reward accumulated so far) as memory: with ``scheduler=True``
the result carries one (:class:`~mcadas.models.EpochScheduler`, one choice per state and
epoch).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import replace as _replace
from functools import partial, reduce

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError, ModelError, NumericalError, UnsupportedError
from ..models.model import Model
from ..models.scheduler import EpochScheduler, Scheduler
from . import graph
from ._common import check_mask, check_opt
from .acyclic import (TRIANGULAR_MIN, LayerPlan, acyclic_layers, layer_blocks, layer_plan,
                      layered_pass, one_solve, with_rhs)
from .dispatch import POLICY_ITERATION_LIMIT, solve_system
from .env import SolverEnv, resolve_env
from .probabilities import until_probabilities
from .result import Accuracy, NumericResult, weakest
from .schedulers import progress_choice
from .solvers import (_SUPERLU_OPTIONS, UNIT_ROUNDOFF, _scc_order, collapse_end_components,
                      greedy_policy)
from .system import Bellman, System, make_system

__all__ = ["RewardDimension", "reward_bounded_until_probabilities"]

#: the most epochs :func:`reward_bounded_until_probabilities` unfolds (each is a solve)
MAX_EPOCHS = 10_000_000
#: the most (epoch, state) choices a scheduler may hold (one byte each, typically)
SCHEDULER_LIMIT = 500_000_000


@dataclass(frozen=True)
class RewardDimension:
    """One reward bound: ``rewards`` per row (choice) of the model, natural numbers;
    ``kind`` ``"upper"`` (the accumulated reward is at most ``limit``) or ``"lower"`` (at
    least ``limit``); ``name`` is how messages call it."""

    rewards: np.ndarray
    kind: str
    limit: int
    name: str = "reward"

    def __post_init__(self):
        if self.kind not in ("upper", "lower"):
            raise InvalidArgumentError(f"a reward bound's kind is 'upper' or 'lower', not "
                                       f"{self.kind!r}", parameter="kind")
        if isinstance(self.limit, bool) or int(self.limit) != self.limit:
            raise InvalidArgumentError(f"the limit of a reward bound must be an integer, got "
                                       f"{self.limit!r}", parameter="limit")


def _integral(model: Model, d: RewardDimension) -> np.ndarray:
    r = np.asarray(d.rewards, dtype=float)
    if r.shape != (model.n_choices,):
        raise ModelError(f"the rewards of {d.name} must have one entry per choice "
                         f"({model.n_choices}), got shape {r.shape}")
    bad = ~np.isfinite(r) | (r < 0)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise UnsupportedError(f"reward bounds need natural-number rewards; {d.name} has "
                               f"{float(r[row])!r} at state {int(model.row_state[row])}"
                               + ("" if not model.is_mdp else f" (choice row {row})"))
    frac = r != np.round(r)
    if frac.any():
        row = int(np.flatnonzero(frac)[0])
        raise UnsupportedError(f"reward bounds need natural-number rewards; {d.name} has "
                               f"{float(r[row])!r} at state {int(model.row_state[row])}: scale the "
                               f"rewards and the bound to integers")
    if r.size and r.max() > 2 ** 53:
        raise UnsupportedError(f"the rewards of {d.name} are too large for exact "
                               f"accumulation (above 2^53)")
    return r.astype(np.int64)


@dataclass
class _Dim:
    rewards: np.ndarray     # int64 per row, divided by their gcd
    lower: bool
    limit: int
    unit: int = 1           # the gcd
    name: str = ""


def _normalise(model, dims: Sequence[RewardDimension]) -> list[_Dim] | None:
    """Integer dimensions divided by their gcd, trivially satisfied ones dropped; None if
    some bound can never hold."""
    out = []
    for d in dims:
        r = _integral(model, d)
        lim = int(d.limit)
        lower = d.kind == "lower"
        if lower and lim <= 0:
            continue                                # acc >= 0 always holds
        if not lower and lim < 0:
            return None                             # acc <= -1 never holds
        nz = r[r > 0]
        if nz.size == 0:
            if lower:
                return None                         # nothing is ever accumulated
            continue                                # acc = 0 <= limit always
        g = reduce(math.gcd, np.unique(nz).tolist())
        out.append(_Dim(r // g, lower, -(-lim // g) if lower else lim // g, g, d.name))
    return out


@dataclass
class _Structure:
    """The epoch problem shared by all epochs with the same saturated lower bounds."""

    done: np.ndarray            # value 1 (psi, every lower bound met)
    maybe: np.ndarray           # solved states
    system: System | None       # over maybe: stay rows inside, exit rows leave (b per epoch)
    b_const: np.ndarray         # b of the stay rows (mass into done)
    groups: list                # (local rows, P rows, reward vector) of the exit rows
    work: System | None         # the system the solver sees (end components collapsed)
    back: np.ndarray | None     # state of `work` of each system state (None: identity)
    layers: np.ndarray | None   # acyclic layers of `work` when it is acyclic
    plan: LayerPlan | None = None   # their backward pass, built once for every epoch
    linear: _LinearEpochs | None | bool = None   # a DTMC's factored I - A (False: none)
    policy: _PolicyEpochs | None | bool = None   # a cyclic MDP's policy solver (False: none)


class _GraphOf:
    """A system as a model for the graph algorithms, plus one absorbing sink (index m) that
    every row which may gain value (an exit, or mass into ``done``) reaches."""

    def __init__(self, system: System, to_sink: np.ndarray):
        m, R = system.m, system.n_rows
        A = system.A
        nr = graph.nnz_rows(A)
        sink_rows = np.flatnonzero(to_sink)
        rows = np.concatenate([nr, sink_rows, [R]])
        cols = np.concatenate([A.indices, np.full(sink_rows.size + 1, m)])
        self.transitions = sp.csr_matrix((np.ones(rows.size), (rows, cols)),
                                         shape=(R + 1, m + 1))
        self.group_starts = np.concatenate([system.gs, [R + 1]])
        self.row_state = np.concatenate([system.row_state, [m]])
        self.n_states = m + 1
        self.n_choices = R + 1

    @property
    def transposed(self):
        if "_t" not in self.__dict__:
            self._t = self.transitions.T.tocsr()
        return self._t


def _structure(model, phi, psi, never, dims: list[_Dim], saturated: tuple, opt,
               rewards: np.ndarray) -> _Structure:
    n = model.n_states
    lower_idx = [i for i, d in enumerate(dims) if d.lower]
    all_met = all(saturated[j] for j in range(len(lower_idx)))
    done = psi & ~never if all_met else np.zeros(n, bool)
    # a row stays in the epoch when every dimension that still counts gives it no reward
    counts = np.ones(len(dims), bool)
    for j, i in enumerate(lower_idx):
        counts[i] = not saturated[j]
    stay = (rewards[:, counts] == 0).all(axis=1) if counts.any() else \
        np.ones(model.n_choices, bool)
    # psi before every lower bound is met does not count: the path goes on through phi
    maybe = phi & ~done & ~never
    empty = _Structure(done, np.zeros(n, bool), None, np.zeros(0), [], None, None, None)
    if not maybe.any():
        return empty
    sysm = make_system(model, maybe, done.astype(float))
    stay_l = stay[sysm.rows]
    # prune the states that no epoch can give a positive value: they cannot reach an exit
    # row or done (under some scheduler for min: Prob0E; under every one for max: Prob0A)
    to_sink = ~stay_l | (stay_l & (sysm.leave > 0) & (sysm.b > 0))
    g = _GraphOf(_stay_only(sysm, stay_l), to_sink)
    sink = np.zeros(g.n_states, bool)
    sink[-1] = True
    true = np.ones(g.n_states, bool)
    zero = (graph.prob0e(g, true, sink) if opt == "min" else graph.prob0(g, true, sink))[:-1]
    if zero.any():
        maybe = maybe.copy()
        maybe[sysm.states[zero]] = False
        if not maybe.any():
            return empty
        sysm = make_system(model, maybe, done.astype(float))
        stay_l = stay[sysm.rows]
    system = _stay_only(sysm, stay_l)
    b_const = np.where(stay_l, sysm.b, 0.0)
    ex = np.flatnonzero(~stay_l)
    groups = []
    if ex.size:
        vecs = rewards[sysm.rows[ex]]
        uniq, inv = np.unique(vecs, axis=0, return_inverse=True)
        inv = np.asarray(inv).reshape(-1)
        P = model.transitions
        for k in range(uniq.shape[0]):
            loc = ex[inv == k]
            groups.append((loc, P[sysm.rows[loc]], uniq[k]))
    work, back = system, None
    if opt == "max" and not system.deterministic:
        q, new_id, label, _ = collapse_end_components(system)
        if label is not None:
            work, back = q, new_id
    layers = acyclic_layers(work)
    plan = None
    if layers is not None and not (one_solve(work) and work.m > TRIANGULAR_MIN):
        plan = layer_plan(work, layers)
        layer_blocks(plan)          # cached on the plan, shared by with_rhs's copies
    return _Structure(done, maybe, system, b_const, groups, work, back, layers, plan)


def _stay_only(sysm: System, stay_l: np.ndarray) -> System:
    """The system with the exit rows' successors removed (they leave to lower epochs)."""
    A = sysm.A
    if stay_l.all():
        return sysm
    keep = stay_l[graph.nnz_rows(A)]
    A2 = sp.csr_matrix((A.data[keep], A.indices[keep], np.concatenate(
        [[0], np.cumsum(np.bincount(graph.nnz_rows(A)[keep], minlength=A.shape[0]))])),
        shape=A.shape)
    ex = ~stay_l
    return _replace(sysm, A=A2, b=np.where(stay_l, sysm.b, 0.0),
                    closed=sysm.closed & stay_l, offdiag=np.where(ex, 1.0, sysm.offdiag),
                    leave=np.where(ex, 1.0, sysm.leave))


def reward_bounded_until_probabilities(
        model: Model, phi: np.ndarray, psi: np.ndarray, dims: Sequence[RewardDimension], *,
        opt: str | None = None, env: SolverEnv | None = None, scheduler: bool = False,
        progress: Callable[[int, int], None] | None = None) -> NumericResult:
    """P(phi U psi) with reward bounds, per state; on an MDP the min or max over schedulers.

    A path satisfies it when it reaches a psi state at some step ``i``, all states before
    step ``i`` satisfy phi, and for every dimension the reward accumulated over the first
    ``i`` steps (the rewards of the rows taken at steps ``0..i-1``) is at most (``upper``)
    or at least (``lower``) its limit.  ``progress(done, total)`` is called after each epoch.
    With ``scheduler`` (MDPs) the result carries an optimal
    :class:`~mcadas.models.EpochScheduler` (its memory: the epoch), from the optimal choices
    of every epoch (greedy for min; for max among the optimal choices one that makes
    progress towards an exit of the epoch, so no zero-reward end component traps it).

    >>> import numpy as np, scipy.sparse as sp
    >>> from mcadas.models import Dtmc
    >>> # a fair coin flipped until heads; each flip costs 1
    >>> m = Dtmc(sp.csr_matrix(np.array([[.5, .5], [0, 1.]])), initial_states=[0])
    >>> heads = np.array([False, True])
    >>> cost = np.array([1.0, 0.0])
    >>> r = reward_bounded_until_probabilities(m, np.ones(2, bool), heads,
    ...                                        [RewardDimension(cost, "upper", 3)])
    >>> float(r.values[0])                 # heads within 3 flips: 1 - 1/8
    0.875
    """
    env = resolve_env(env)
    opt = check_opt(model, opt)
    phi = check_mask(model, phi, "phi")
    psi = check_mask(model, psi, "psi")
    n = model.n_states
    nd = _normalise(model, dims)
    want_sched = scheduler and model.is_mdp
    if nd is None:
        z = np.zeros(n)
        return NumericResult(z, z, z, Accuracy.EXACT, "reward-bounded (unsatisfiable bound)",
                             scheduler=Scheduler(np.zeros(n, np.int64)) if want_sched
                             else None)
    if not nd:
        return until_probabilities(model, phi, psi, opt=opt, env=env, scheduler=want_sched)
    shape = tuple(d.limit + 1 for d in nd)
    total = int(np.prod(shape, dtype=object))
    if total > MAX_EPOCHS:
        raise UnsupportedError(f"the reward bounds need {total} epochs (more than "
                               f"{MAX_EPOCHS}); use smaller bounds or coarser rewards")
    rewards = np.stack([d.rewards for d in nd], axis=1)                  # rows x D
    lower = np.array([d.lower for d in nd])
    # unbounded Prob0 (for the optimising side): zero in every epoch
    if opt == "min":
        never = graph.prob0e(model, phi, psi)
    else:
        never = graph.prob0(model, phi, psi)
    # each epoch to an absolute precision: errors add up over the epochs (at most `total`
    # of them) and values far from the target are tiny, which a relative criterion would
    # chase for ever; 1e-3 * precision in all leaves the relative precision asked for at
    # values above 1e-3 (the result's bounds say what was reached everywhere)
    env_e = env.with_(precision=max(float(env.precision) * 1e-3 / total, 1e-14),
                      relative=False)
    cache: dict[tuple, _Structure] = {}
    store: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    # epochs run in lexicographic order (the last counter fastest); epoch c reads epochs at
    # most `window` positions back (c - r for a row's reward vector r, clamped upwards), so
    # the one `window` positions back is dropped once c is done
    strides = np.cumprod((shape[1:] + (1,))[::-1])[::-1]
    window = int(np.dot(rewards.max(axis=0), strides))
    order: list[tuple] = []
    choices = None
    if want_sched:
        if total * n > SCHEDULER_LIMIT:
            raise UnsupportedError(f"a scheduler for these reward bounds needs a choice per "
                                   f"state and epoch ({total} epochs x {n} states, more than "
                                   f"{SCHEDULER_LIMIT:.0e}); check without a scheduler, or "
                                   f"with smaller bounds")
        ctype = np.int8 if np.diff(model.group_starts).max(initial=1) < 128 else np.int32
        choices = np.zeros((total, n), ctype)
        sched_cache: dict[tuple, tuple] = {}
    accs: list[Accuracy] = []
    methods: dict[str, None] = {}
    iterations = 0
    two_solves = 0
    for done_count, c in enumerate(np.ndindex(*shape), start=1):
        sat = tuple(bool(c[i] == 0) for i in range(len(nd)) if nd[i].lower)
        st = cache.get(sat)
        if st is None:
            st = cache[sat] = _structure(model, phi, psi, never, nd, sat, opt, rewards)
        vals = st.done.astype(float)
        lo, up = vals.copy(), vals.copy()
        if st.system is not None:
            b_lo = st.b_const.copy()
            b_up = st.b_const.copy()
            exact_in = True
            ca = np.asarray(c)
            for loc, P_g, vec in st.groups:
                tgt = ca - vec
                tgt = np.where(lower, np.maximum(tgt, 0), tgt)
                if (tgt < 0).any():
                    continue                         # an upper budget is exceeded: 0
                v, vl, vu = store[tuple(int(x) for x in tgt)]
                b_lo[loc] = P_g @ vl
                if vl is vu:
                    b_up[loc] = b_lo[loc]
                else:
                    b_up[loc] = P_g @ vu
                    exact_in = exact_in and bool((vl == vu).all())
            out_lo = _solve(st, b_lo, opt, env_e)
            out_up = out_lo if exact_in else _solve(st, b_up, opt, env_e, side="up")
            two_solves += not exact_in
            for o in (out_lo, out_up) if out_up is not out_lo else (out_lo,):
                accs.append(o.accuracy)
                methods[o.method] = None
                iterations += o.iterations
            mid = (out_lo.values + out_up.values) / 2 if out_up is not out_lo \
                else out_lo.values
            idx = st.maybe
            lo[idx] = np.clip(out_lo.lower, 0.0, 1.0)
            up[idx] = np.clip(out_up.upper, 0.0, 1.0)
            vals[idx] = np.clip(mid, lo[idx], up[idx])
        exact = bool((lo == up).all())
        store[c] = (vals, vals, vals) if exact and (vals == lo).all() else (vals, lo, up)
        if choices is not None:
            rows = sched_cache.get(sat)
            if rows is None:
                rows = sched_cache[sat] = _row_groups(model, nd, sat, rewards)
            tol = 1e-12 if exact else 4 * float(env.precision)
            choices[done_count - 1] = _epoch_choice(model, rows, c, lower, store, st, opt,
                                                    tol)
        order.append(c)
        if len(order) > window:
            del store[order[-1 - window]]            # no later epoch reads it
        if progress is not None:
            progress(done_count, total)
    vals, lo, up = store[tuple(d.limit for d in nd)]
    acc = weakest(Accuracy.EXACT, *accs)
    method = "reward-bounded epochs (" + "+".join(methods or {"graph": None}) + ")"
    notes: tuple[str, ...] = (f"{total} epochs over {len(nd)} reward bound{'s' * (len(nd) > 1)}",)
    if two_solves:
        notes += (f"{two_solves} epochs solved twice (from the lower and the upper bounds "
                  f"of the epochs they read)",)
    init = model.initial_states
    gap = (up - lo)[init]
    wide = gap > float(env.precision) * (np.abs(lo[init]) if env.relative else 1.0)
    if wide.any():
        notes += (f"the bounds at {int(wide.sum())} initial state(s) are wider than the "
                  f"precision {float(env.precision):g} (largest gap {float(gap.max()):.3g}): "
                  f"each epoch is solved to an absolute precision",)
    sched = None if choices is None else EpochScheduler(
        tuple(d.name for d in nd), tuple("lower" if d.lower else "upper" for d in nd),
        tuple(d.limit for d in nd), tuple(d.unit for d in nd), choices)
    return NumericResult(vals, lo, up, acc, method, iterations, sched, notes)


def _row_groups(model, dims, saturated, rewards):
    """(stay rows, their P rows, [(exit rows, their P rows, reward vector)]) over the whole
    model for the epochs with these saturated lower bounds (scheduler extraction)."""
    lower_idx = [i for i, d in enumerate(dims) if d.lower]
    counts = np.ones(len(dims), bool)
    for j, i in enumerate(lower_idx):
        counts[i] = not saturated[j]
    stay = (rewards[:, counts] == 0).all(axis=1)
    P = model.transitions
    st_rows = np.flatnonzero(stay)
    ex = np.flatnonzero(~stay)
    groups = []
    if ex.size:
        uniq, inv = np.unique(rewards[ex], axis=0, return_inverse=True)
        inv = np.asarray(inv).reshape(-1)
        for k in range(uniq.shape[0]):
            rows = ex[inv == k]
            groups.append((rows, P[rows], uniq[k]))
    return st_rows, P[st_rows], groups


def _epoch_choice(model, rows, c, lower, store, st: _Structure, opt, tol) -> np.ndarray:
    """Optimal local choices of every state at epoch ``c`` (values already in ``store``)."""
    st_rows, P_stay, groups = rows
    vals = store[c][0]
    q = np.zeros(model.n_choices)
    q[st_rows] = P_stay @ vals
    gain = np.zeros(model.n_choices, bool)      # rows that leave the epoch with value
    ca = np.asarray(c)
    for ex_rows, P_g, vec in groups:
        tgt = np.where(lower, np.maximum(ca - vec, 0), ca - vec)
        if (tgt < 0).any():
            continue
        q[ex_rows] = P_g @ store[tuple(int(x) for x in tgt)][0]
        gain[ex_rows] = q[ex_rows] > tol
    gs = model.group_starts
    red = np.maximum.reduceat if opt == "max" else np.minimum.reduceat
    best = red(q, gs[:-1])
    rs = model.row_state
    good = (q >= best[rs] - tol) if opt == "max" else (q <= best[rs] + tol)
    first = graph.group_first(model, good)
    choice = np.where(first >= 0, first - gs[:-1], 0)
    if opt == "max":
        # among the optimal rows, one that moves towards an exit with value or into done:
        # states with such an exit take it, the others follow optimal zero-reward rows
        # one BFS layer closer (so no zero-reward end component traps the maximiser)
        exit_state = graph.group_any(model, good & gain)
        first_exit = graph.group_first(model, good & gain)
        decide = st.maybe & (vals > tol) & ~exit_state
        sources = st.done | exit_state
        stay_good = np.zeros(model.n_choices, bool)
        stay_good[st_rows] = True
        ch, ok = progress_choice(model, sources, good & stay_good, decide)
        choice = np.where(exit_state, first_exit - gs[:-1], choice)
        choice = np.where(ok, ch, choice)
    return choice


class _LinearEpochs:
    """The epochs of a DTMC whose zero-reward part is cyclic: ``I - A`` is the same in every
    epoch, so it is factored once (SuperLU) and each epoch costs two triangular solves.
    Each solution carries the a-posteriori certificate of
    :func:`mcadas.engine.solvers.linear_solve` (residual times ``(I - A)^-1 1``), accepted
    whatever its size: tiny values far from the target (typical of a small budget) would
    fail a relative tolerance, and the certified bounds are what the epochs propagate."""

    def __init__(self, system: System):
        import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up

        m = system.m
        M = (sp.identity(m, format="csc") - system.A.tocsc()).tocsc()
        self.M = M.tocsr()
        self.absM = abs(self.M)
        self.k = int(np.diff(self.M.indptr).max(initial=1))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            self.lu = spla.splu(M)
            self.w = self.lu.solve(np.ones(m))
        if not (np.isfinite(self.w).all() and (self.w >= 0).all()
                and UNIT_ROUNDOFF * float(self.w.max(initial=0)) < 0.01):
            raise NumericalError("ill-conditioned epoch system")

    def solve(self, b: np.ndarray) -> NumericResult | None:
        x = self.lu.solve(b)
        if not np.isfinite(x).all():
            return None
        r = b - self.M @ x
        pad = (self.k + 2) * UNIT_ROUNDOFF * (self.absM @ np.abs(x) + np.abs(b))
        rmax = float(np.max(np.abs(r) + pad, initial=0))
        err = rmax * self.w * 1.02 + 2 * UNIT_ROUNDOFF * np.abs(x)
        return NumericResult(x, x - err, x + err, Accuracy.BOUNDED, "linear (factored once)", 1)


def _solve(st: _Structure, b: np.ndarray, opt, env, side: str = "") -> NumericResult:
    """One epoch: the structure's system with right-hand side ``b`` (``side``: which of an
    epoch's two solves, for the warm starts of policy iteration)."""
    assert st.system is not None and st.work is not None
    if st.plan is None and st.work.deterministic and st.work.m and \
            env.method in ("auto", "linear") and st.linear is not False:
        if st.linear is None:
            try:
                st.linear = _LinearEpochs(st.work)
            except (NumericalError, RuntimeError, MemoryError, Warning):
                st.linear = False
        if st.linear:
            assert isinstance(st.linear, _LinearEpochs)
            got = st.linear.solve(b if st.back is None else b[st.work.rows])
            if got is not None:
                return got
    if st.back is None:
        work = _replace(st.work, b=b)
    else:
        q = st.work
        valid = q.rows >= 0
        work = _replace(q, b=np.where(valid, b[np.where(valid, q.rows, 0)], 0.0))
    # a cyclic MDP part: policy iteration on factored policies (None: not applicable, or
    # its certificate failed)
    pe = _policy_epochs(st, env)
    out = pe.solve(work.b, opt, side) if pe is not None else None
    if out is not None:
        pass
    elif st.plan is not None and env.method in ("auto", "acyclic", "topological"):
        # acyclic: the backward pass planned once for every epoch
        x = layered_pass(with_rhs(st.plan, work.b[st.plan.order]),
                         None if work.deterministic else opt)
        out = NumericResult(x, x, x, Accuracy.EXACT, "acyclic", st.plan.n_layers)
    else:
        try:
            out = solve_system(work, opt, env, kind="prob", layers=st.layers)
        except NumericalError:
            # interval iteration run to a very small gap can see its lower bound ratchet
            # past the upper one by rounding: once more with a coarser gap
            coarse = env.with_(precision=min(float(env.precision) * 1e4, 1e-6))
            out = solve_system(work, opt, coarse, kind="prob", layers=st.layers)
    if st.back is not None:
        out = out.replace(values=out.values[st.back], lower=out.lower[st.back],
                          upper=out.upper[st.back])
    return out


def _policy_epochs(st: _Structure, env) -> _PolicyEpochs | None:
    """The structure's policy-iteration solver when its part is a cyclic MDP (made on first
    use), else None."""
    if st.policy is None:
        st.policy = False
        if st.work is not None and st.layers is None and not st.work.deterministic and \
                env.method in ("auto", "policy") and 0 < st.work.m <= POLICY_ITERATION_LIMIT:
            try:
                st.policy = _PolicyEpochs(st.work)
            except (NumericalError, RuntimeError, MemoryError, Warning):
                pass
    return st.policy if isinstance(st.policy, _PolicyEpochs) else None


class _PolicyEpochs:
    """The epochs of an MDP whose zero-reward part is cyclic: the matrix ``A`` of the
    system is the same in every epoch, only ``b`` (what the exits lead to) changes.  So

    * each epoch runs policy iteration from the previous epoch's optimal policy (usually
      optimal again: one policy evaluation), and the sparse LU of ``I - A_sigma`` is kept
      for the last policies, so an unchanged policy costs two triangular solves;
    * the result is certified without iterating on the (possibly slowly mixing) part:
      ``y``, a sound upper bound on the expected number of steps before the system is left
      under *any* scheduler (``A_r y <= y - beta`` for every row ``r``), is computed once;
      then for any ``x`` with ``|Phi(x) - x| <= rho``, ``x + e y`` with ``e beta >= rho``
      satisfies ``Phi(u) <= u`` and ``x - e y`` satisfies ``Phi(l) >= l``, for min as for
      max (Phi(x + e y) <= Phi(x) + e max_r A_r y).  The fixpoint is unique (no end
      component is left: Prob0E pruned them for min, they are collapsed for max), so by
      Park induction the value lies in ``[l, u]``; both are checked once more with the
      Bellman operator and the rounding slack of :func:`~mcadas.engine.solvers.certify`.

    Interval iteration on a slowly mixing part (a random walk on a ring) needs millions of
    steps per epoch; this costs a few triangular solves.  The certified error is about the
    rounding error times ``y`` (the condition of the part), whatever the precision asked
    for; the epochs propagate whatever bounds they get, as with :class:`_LinearEpochs`."""

    #: factorisations kept (the policies of the last epochs, and of ``y``)
    KEEP = 3
    #: policy evaluations per epoch before the policy at hand is certified as it is
    MAX_STEPS = 60
    #: value-iteration steps between two evaluations (one SpMV each; an LU costs ~100)
    VI_STEPS = 16

    def __init__(self, system: System):
        from collections import OrderedDict
        self.system = system
        self.A = system.A.tocsr()
        self.starts = system.gs[:-1]
        self.k = int(np.diff(self.A.indptr).max(initial=1)) + 2
        self.gamma = (self.k + 1) * UNIT_ROUNDOFF
        self.lus: OrderedDict[bytes, tuple] = OrderedDict()
        self.bells = {o: Bellman(system, o) for o in ("min", "max")}
        # one state order for the LU of every policy: the strongly connected components of
        # all rows together in topological order, reverse Cuthill-McKee inside the large
        # ones (solvers._scc_order); a policy's chain is a subgraph, so the order is block
        # triangular for it too.  The columns of A renumbered in that order, once.
        from scipy.sparse.csgraph import connected_components
        m = system.m
        G = sp.csr_matrix((np.ones(self.A.nnz, np.int8),
                           (system.row_state[graph.nnz_rows(self.A)], self.A.indices)),
                          shape=(m, m))
        ncomp, lab = connected_components(G, directed=True, connection="strong")
        self.perm = _scc_order(G, ncomp, lab)
        del G
        pos = np.empty(m, np.int64)
        pos[self.perm] = np.arange(m)
        self.Ap = sp.csr_matrix((self.A.data.copy(),     # sorted below: not A's arrays
                                 pos[self.A.indices].astype(self.A.indices.dtype),
                                 self.A.indptr.copy()), shape=self.A.shape)
        self.Ap.sort_indices()
        self.eye = sp.identity(m, format="csr")
        self.choice: dict[str, np.ndarray] = {}
        self.evaluations = 0
        # y: the most expected steps to leave the system (every scheduler is proper here)
        ones = np.ones(system.n_rows)
        start = greedy_policy(_replace(system, b=ones), "max")
        y, _, _ = self._iterate(ones, "max", start)
        if not (np.isfinite(y).all() and (y >= 0).all()) or \
                UNIT_ROUNDOFF * float(y.max(initial=0)) >= 1e-3:
            raise NumericalError("ill-conditioned epoch system")
        # exact A_r y <= fl(A_r y) (1 + 2 gamma) (entries and y are non-negative)
        ay = self.bells["max"].reduce(self.A @ y) * (1 + 2 * self.gamma)
        beta = float(np.min(y - ay, initial=np.inf)) * (1 - 1e-9)
        if not beta >= 0.25:
            raise NumericalError("no certified bound on the steps within the epoch system")
        self.y, self.beta = y, beta

    def _evaluate(self, choice: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The value of the policy ``choice`` for right-hand side ``b``: one sparse LU per
        policy (kept for the next epochs), in the order computed once."""
        rows = (self.starts + choice)[self.perm]       # the policy's rows, in that order
        key = choice.tobytes()
        got = self.lus.get(key)
        if got is None:
            M = (self.eye - self.Ap[rows]).tocsr()
            M.sort_indices()
            got = (_factor(M), M, M.astype(np.longdouble))
            self.lus[key] = got
            if len(self.lus) > self.KEEP:
                self.lus.popitem(last=False)
        else:
            self.lus.move_to_end(key)
        solve, M, Ml = got
        bs = b[rows]
        x = solve(bs)
        # iterative refinement with residuals in extended precision: the solution to about
        # the rounding of x itself, whatever the condition of I - A_sigma (a slowly mixing
        # part has condition ~ the expected time to leave it, 1e6 on a 3000-state ring)
        bl = bs.astype(np.longdouble)
        xl = x.astype(np.longdouble)
        for _ in range(2):
            xl += solve((bl - Ml @ xl).astype(float))
        self.evaluations += 1
        out = np.empty(self.system.m)
        out[self.perm] = xl
        return out

    def _iterate(self, b: np.ndarray, opt: str, choice: np.ndarray):
        """Howard's policy iteration from ``choice``: ``(x, choice, Phi(x))``."""
        bell = self.bells[opt]
        choice = choice.astype(np.int64, copy=True)
        for _ in range(self.MAX_STEPS):
            x = self._evaluate(choice, b)
            if not np.isfinite(x).all():
                raise NumericalError("policy evaluation failed")
            q = self.A @ x
            q += b
            best = bell.reduce(q)
            cur = q[self.starts + choice]
            # switch on an improvement above the rounding of q only (and above 1e-18 of the
            # largest value: subnormal values far from the target carry no precision)
            floor = 1e-2 * UNIT_ROUNDOFF * float(np.max(np.abs(x), initial=0)) + 1e-300
            tol = 16 * self.gamma * np.maximum(np.abs(best), np.abs(cur)) + floor
            better = (best > cur + tol) if opt == "max" else (best < cur - tol)
            if not better.any():
                break
            # a few value-iteration steps from x (a sub-solution for max, a super-solution
            # for min, so the greedy policy of the iterate improves on the evaluated one):
            # on a slowly mixing part a switch moves the optimal policy's boundary by one
            # state per evaluation, the steps move it by up to VI_STEPS
            v = best
            for _ in range(self.VI_STEPS):
                qv = self.A @ v
                qv += b
                v = bell.reduce(qv)
            choice = bell.argopt(qv, v, tol=floor, prefer=choice)
        return x, choice, best

    def solve(self, b: np.ndarray, opt: str, side: str = "") -> NumericResult | None:
        """The epoch with right-hand side ``b``, certified; None if the certificate fails."""
        # warm start: the last optimal policy of the same side (the solves from the lower and
        # from the upper bounds of what the epochs read see slightly different exits)
        start = self.choice.get(opt + side)
        if start is None:
            start = self.choice.get(opt)
        if start is None:
            start = greedy_policy(_replace(self.system, b=b), opt)
        before = self.evaluations
        try:
            x, choice, phi = self._iterate(b, opt, start)
        except (NumericalError, RuntimeError, Warning):
            return None
        self.choice[opt + side] = choice
        bell = self.bells[opt]
        # |Phi(x) - x| exactly, from the computed one and the rounding of computing it
        rho = float(np.max(np.abs(phi - x), initial=0)) + \
            2 * self.gamma * float(np.max(phi, initial=0)) + 1e-300
        xmax = float(np.max(np.abs(x), initial=0))
        e = 2 * (rho + 4 * UNIT_ROUNDOFF * xmax) / self.beta
        tiny = (self.k + 1) * np.finfo(float).smallest_subnormal
        for _ in range(4):
            u = np.minimum(x + e * self.y, 1.0)
            lo = np.maximum(x - e * self.y, 0.0)
            qu = self.A @ u
            qu += b
            bu = bell.reduce(qu)
            ql = self.A @ lo
            ql += b
            bl = bell.reduce(ql)
            if (bu <= u + 2 * self.gamma * bu + tiny).all() and \
                    (bl >= lo - 2 * self.gamma * bl - tiny).all():
                return NumericResult(np.clip(x, lo, u), lo, u, Accuracy.BOUNDED,
                                     "policy (factored per policy)",
                                     self.evaluations - before)
            e *= 16
        return None


def _factor(M: sp.csr_matrix) -> Callable[[np.ndarray], np.ndarray]:
    """``r -> M^-1 r`` for ``M = I - C`` of a chain ``C`` (SuperLU, once), without
    reordering (the caller's order), the transpose factorised as in
    :func:`mcadas.engine.solvers._sparse_lu_solve` (its columns are diagonally dominant:
    partial pivoting keeps the diagonal)."""
    import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up

    m = M.shape[0]
    MT = sp.csc_matrix((M.data, M.indices, M.indptr), shape=(m, m))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lu = spla.splu(MT, permc_spec="NATURAL", **_SUPERLU_OPTIONS)
    return partial(lu.solve, trans="T")

"""Probabilities: P(phi U psi), P(F psi), P(X psi), step-bounded until, and batches of
reachability targets on acyclic models.

Each entry point fixes the qualitative states first (graph precomputation), builds the
system on the undecided states, solves it with :func:`mcadas.engine.dispatch.solve_system`
and returns a :class:`~mcadas.engine.result.NumericResult`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ModelError
from ..models.model import Model
from ..models.scheduler import Scheduler
from . import graph
from ._common import assemble, check_mask, check_opt, clip01
from .acyclic import acyclic_layers, layered_pass, model_layer_plan
from .cumulative import long_horizon_cumulative, safe_total_upper
from .dispatch import solve_system
from .env import SolverEnv, resolve_env
from .result import Accuracy, NumericResult
from .schedulers import compose_lower, step_scheduler, until_scheduler
from .solvers import bounded_iterate
from .system import Bellman, full_bellman, make_system

__all__ = [
    "bounded_until_probabilities",
    "next_probabilities",
    "reachability_probabilities",
    "reachability_probabilities_many",
    "until_probabilities",
    "LONG_STEP_BOUND",
]

#: step bounds above this are iterated only until certified bounds meet the precision
#: (``F<=1000000`` costs what convergence costs); at or below it, exactly ``k`` steps
LONG_STEP_BOUND = 4096


def until_probabilities(model: Model, phi: np.ndarray, psi: np.ndarray, *, opt: str | None = None,
                        env: SolverEnv | None = None, scheduler: bool = False,
                        ) -> NumericResult:
    """P(phi U psi) per state; on an MDP the min or max over schedulers.

    >>> import numpy as np, scipy.sparse as sp
    >>> from mcadas.models import Dtmc
    >>> m = Dtmc(sp.csr_matrix(np.array([[0.5, 0.25, 0.25], [0, 1, 0], [0, 0, 1.]])),
    ...          initial_states=[0])
    >>> r = until_probabilities(m, np.ones(3, bool), np.array([False, True, False]))
    >>> float(r.values[0]), str(r.accuracy)
    (0.5, 'exact')
    """
    env = resolve_env(env)
    opt = check_opt(model, opt)
    phi = check_mask(model, phi, "phi")
    psi = check_mask(model, psi, "psi")
    out: NumericResult | None = None
    if opt is None:
        no = graph.prob0(model, phi, psi)
        yes = graph.prob1(model, phi, psi, no)
    elif opt == "min":
        no = graph.prob0e(model, phi, psi)
        yes = graph.prob1a(model, phi, psi, no)
    else:
        no = graph.prob0a(model, phi, psi)
        maybe = ~(psi | no)
        system = make_system(model, maybe, psi.astype(float))
        if env.method in ("auto", "acyclic", "topological"):
            # Prob1E needs the end components; when the undecided part is acyclic the
            # backward pass is exact without it, so skip it
            layers = acyclic_layers(system)
            if layers is not None:
                yes = psi
                out = solve_system(system, opt, env, kind="prob", layers=layers)
        if out is None:
            work, new_id, avoid = _pmax_quotient(model, system, no)
            yes = psi.copy()
            yes[np.flatnonzero(maybe)[avoid[new_id]]] = True
            if not scheduler and env.method != "acyclic":
                # solve on the quotient the Prob1E pass has built (no end component left:
                # no second collapse), with its Pmax = 1 states fixed; the system before
                # the collapse and the whole quotient are dropped first (on zeroconf-1000-8
                # each is ~100 MB beside the one solved)
                sub = _quotient_rest(work, avoid)
                del work, system
                out = _solve_quotient(sub, new_id, avoid, env)
    assert yes is not None
    if out is None:
        maybe = ~(yes | no)
        system = make_system(model, maybe, yes.astype(float))
        out = solve_system(system, opt, env, kind="prob", collapse=(opt == "max"))
    values, lower, upper = clip01(*assemble(model, maybe, yes, out))
    sched = None
    if scheduler and model.is_mdp:
        sched = Scheduler(until_scheduler(model, phi, psi, yes, no, maybe, values, out,
                                           system, opt, env))
    return NumericResult(values, lower, upper, out.accuracy, out.method, out.iterations,
                         sched, out.notes)


def prob1e_quotient(model: Model, phi: np.ndarray, psi: np.ndarray,
                    no: np.ndarray | None = None) -> np.ndarray:
    """States where Pmax(phi U psi) = 1: the same set as :func:`graph.prob1e`, by one
    maximal-end-component pass and one counting BFS instead of a nested fixpoint.

    ``no`` is Prob0A (Pmax = 0).  Collapse the maximal end components of the undecided
    states ``~(psi | no)``: the quotient has no end component, so every scheduler leaves
    it almost surely, either into ``psi`` or into a value-0 exit (a row into ``no``, or the
    stay-forever row of a collapsed component without exits).  Pmax = 1 there iff some
    scheduler avoids the value-0 exits surely: the complement of Prob>0A of those exits
    (:func:`graph.prob0e` on the quotient with one sink state for them).  Collapsing
    end components preserves Pmax, so the sets agree state by state.  (zeroconf N=1000
    K=2: 28 rounds of the nested fixpoint, each a full BFS, against one pass.)"""
    if no is None:
        no = graph.prob0a(model, phi, psi)
    maybe = ~(psi | no)
    yes = psi.copy()
    if not maybe.any():
        return yes
    _, new_id, avoid = _pmax_quotient(model, make_system(model, maybe, psi.astype(float)),
                                      no)
    yes[np.flatnonzero(maybe)[avoid[new_id]]] = True
    return yes


def _pmax_quotient(model: Model, system, no: np.ndarray):
    """``(quotient, new_id, avoid)`` for :func:`prob1e_quotient`: the system on the
    undecided states with its maximal end components collapsed, the quotient state of
    every system state, and the quotient states with Pmax = 1."""
    import scipy.sparse as sp

    from .solvers import _Graph, collapse_end_components
    from .system import System

    work, new_id, label, _ = collapse_end_components(system)
    m, R = work.m, work.n_rows
    bad = work.rows < 0                 # the stay rows of components without exits
    parent = work.rows[~bad]            # rows of ``system`` (of the model: no component)
    bad[~bad] = graph.row_any(model, no)[parent if label is None else system.rows[parent]]
    # the quotient plus one sink state (index m, one self-loop row) entered by the bad rows
    A = work.A.tocoo()
    nb = np.flatnonzero(bad)
    rows = np.concatenate([A.row, nb, [R]])
    cols = np.concatenate([A.col, np.full(nb.size, m), [m]])
    ext = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(R + 1, m + 1))
    gs = np.append(work.gs, R + 1)
    g = _Graph(System(ext, np.zeros(R + 1), gs, np.arange(m + 1), np.arange(R + 1),
                      np.ones(R + 1, bool), np.ones(R + 1), np.zeros(R + 1)))
    sink = np.zeros(m + 1, bool)
    sink[m] = True
    avoid = graph.prob0e(g, np.ones(m + 1, bool), sink)[:m]
    return work, new_id, avoid


def _quotient_rest(work, avoid: np.ndarray):
    """The end-component quotient ``work`` without its Pmax = 1 states ``avoid`` (their
    value 1 folded into ``b``): a system without end components (removing states creates
    none)."""
    from .system import sub_system

    return sub_system(work, np.flatnonzero(~avoid), avoid.astype(float))


def _solve_quotient(sub, new_id: np.ndarray, avoid: np.ndarray, env) -> NumericResult:
    """Pmax on :func:`_quotient_rest` ``sub``, solved by the dispatcher without a second
    collapse; values per original undecided state (through ``new_id``)."""
    idx = np.flatnonzero(~avoid)
    one = avoid.astype(float)
    out = solve_system(sub, "max", env, kind="prob")
    parts = []
    for v in (out.values, out.lower, out.upper):
        full = one.copy()
        full[idx] = v
        parts.append(full[new_id])
    return NumericResult(parts[0], parts[1], parts[2], out.accuracy, out.method,
                         out.iterations, notes=out.notes)


def reachability_probabilities(model: Model, target: np.ndarray, **kw: Any) -> NumericResult:
    """P(F target): :func:`until_probabilities` with phi = true."""
    return until_probabilities(model, np.ones(model.n_states, bool), target, **kw)


def next_probabilities(model: Model, psi: np.ndarray, *, opt: str | None = None,
                       scheduler: bool = False) -> NumericResult:
    """P(X psi): one step, exact."""
    opt = check_opt(model, opt)
    psi = check_mask(model, psi, "psi")
    bell = full_bellman(model, opt)
    q = bell.q(psi.astype(float))
    v = bell.reduce(q)
    ch = bell.argopt(q, v)
    v = np.clip(v, 0, 1)
    return NumericResult(v, v, v, Accuracy.EXACT, "one step", 1,
                         Scheduler(ch) if scheduler and model.is_mdp else None)


def bounded_until_probabilities(model: Model, phi: np.ndarray, psi: np.ndarray, k: int, *,
                                opt: str | None = None, scheduler: bool = False,
                                lower_steps: int = 0, env: SolverEnv | None = None,
                                ) -> NumericResult:
    """P(phi U[lower_steps, lower_steps + k] psi): ``psi`` within ``k`` steps after
    ``lower_steps`` steps of ``phi``.  ``k = None`` means unbounded after the lower bound
    (``U>=lower_steps``).  Exact (k matrix-vector products) up to :data:`LONG_STEP_BOUND`
    steps.  Beyond it (and without a scheduler) the iteration stops once certified bounds
    meet ``env``'s precision: ``P(F<=k)`` is the reward of ``k`` steps that pay the
    probability of entering ``psi`` (:mod:`mcadas.engine.cumulative`), grows with ``k`` and
    is at most the unbounded probability, whose certified upper bound caps the growth."""
    opt = check_opt(model, opt)
    phi = check_mask(model, phi, "phi")
    psi = check_mask(model, psi, "psi")
    if k is not None and k < 0:
        raise ModelError("step bound must be non-negative")
    n = model.n_states
    sched = None
    acc, meth, iters = Accuracy.EXACT, "bounded", k or 0
    notes: tuple[str, ...] = ()
    if k is None:
        res = until_probabilities(model, phi, psi, opt=opt, env=env, scheduler=scheduler)
        y = res.values
        lo, up = res.lower, res.upper
        acc, meth, iters = res.accuracy, res.method, res.iterations
        sched = res.scheduler
    else:
        maybe = phi & ~psi & ~graph.prob0(model, phi, psi)
        system = make_system(model, maybe, psi.astype(float))
        record = scheduler and model.is_mdp
        y = psi.astype(float)
        lo = up = None
        if not record and k > LONG_STEP_BOUND:
            env = resolve_env(env)
            unbounded = safe_total_upper(
                lambda: until_probabilities(model, phi, psi, opt=opt, env=env), maybe)
            res = long_horizon_cumulative(system, opt, k, env, unbounded)
            acc, meth, iters, notes = res.accuracy, res.method, res.iterations, res.notes
            y[maybe] = res.values
            if acc is not Accuracy.EXACT:
                lo, up = y.copy(), y.copy()
                lo[maybe], up[maybe] = res.lower, res.upper
        else:
            x, decisions = bounded_iterate(system, opt, k, np.zeros(system.m), record)
            y[maybe] = x
            if record:
                sched = step_scheduler(model, system, decisions, k)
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
            sched = compose_lower(model, pre, sched, lower_steps)
    y = np.clip(y, 0, 1)
    return NumericResult(y, y if lo is None else np.clip(lo, 0, 1),
                         y if up is None else np.clip(up, 0, 1), acc, meth, iters, sched,
                         notes)


def reachability_probabilities_many(model: Model, targets: ArrayLike, *,
                                    opt: str | None = None) -> NumericResult | None:
    """P(F target_j) for several targets at once (``targets``: n x k boolean), exact, when
    the model's only cycles are self-loops (as in the ADAS models); ``None`` otherwise.

    One backward pass over the topological layers handles all k columns together (a sparse
    matrix times an n x k block per layer), so k deadlines cost little more than one.  No
    graph precomputation is needed on such models: a row that only loops on its state is
    worth 0 (staying forever never reaches the target), which is right for min and max.
    """
    opt = check_opt(model, opt)
    targets = np.asarray(targets, bool)
    if targets.ndim != 2 or targets.shape[0] != model.n_states:
        raise ModelError("targets must be an n_states x k boolean array")
    _n, k = targets.shape
    plan = model_layer_plan(model)
    if plan is None:
        return None
    X = layered_pass(plan, opt, k=k, use_b=False, targets=targets, dead_rows="zero")
    # in place (an n x k block: new temporaries cost more than the work)
    np.clip(X, 0.0, 1.0, out=X)
    np.copyto(X, 1.0, where=targets)
    return NumericResult(X, X, X, Accuracy.EXACT, "acyclic (batched)", plan.n_layers)

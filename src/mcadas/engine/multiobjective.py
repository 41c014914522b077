"""Multi-objective model checking of MDPs, formula-free: Pareto fronts with a scheduler for
every point, achievability and numerical queries (``multi(...)`` in PRISM/Storm syntax).

Method (Forejt, Kwiatkowska, Parker, "Pareto curves for probabilistic model checking",
ATVA 2012; design/algorithms.md section 12):

1. **Objectives become total rewards** on a *work model*: ``P [phi U psi]`` pays 1 when
   ``psi`` is first entered, ``R [C<=k]`` pays while fewer than k steps are taken, and so
   on.  A product with one "still undecided" bit per objective is built only when the
   objective's decided states are not closed, and a product with a step counter only for
   step-bounded objectives (a memoryless scheduler of the product is step-dependent on the
   model).  All objectives are then maximised in *max space* ``y = sign * x`` (minimised
   objectives negated).
2. **Weighted sums.**  For a weight vector ``w > 0`` the scalar problem
   ``max_sigma w . y(sigma)`` is a total-reward problem.  On acyclic work models (the ADAS
   MDPs: no cycles but self-loops) one exact backward pass over the topological layers
   computes the weighted optimum, a deterministic memoryless optimal scheduler and, in the
   same pass, every objective's value under it.  On cyclic models the end components whose
   rows pay nothing in any objective (*neutral* end components, the Pmax trap) are collapsed
   once, with an explicit "stay forever" row, and Howard's policy iteration from a proper
   policy solves the quotient exactly (sparse LU), then one LU with k right-hand sides
   evaluates the objectives.  Zero weights are raised to a tiny positive floor, so every
   vertex found is Pareto optimal and ties between choices are broken in favour of the other
   objectives.
3. **Refinement.**  The inner approximation is the downward closure of the convex hull of
   the vertices found; the outer approximation is the intersection of the halfspaces
   ``w . y <= w . y_w``.  The distance of an outer vertex ``v`` to the inner set is the
   smallest ``t`` with ``v - t*1`` inside it (absolute, in objective units).  The next
   weight vector is the normal of the inner facet farthest from the outer vertex with the
   largest distance; the loop ends when that distance is at most the precision.
4. **Schedulers.**  Every vertex comes with its deterministic memoryless scheduler (on the
   work model); a point between vertices is realised by a :class:`MixtureScheduler`
   (randomise once at the start), which on models whose runs leave every choice state
   after finitely many visits (e.g. acyclic ones) converts to a randomised memoryless
   scheduler with the same expected visit counts, hence the same objective values.

The exact linear program over occupation measures (Etessami, Kwiatkowska, Vardi,
Yannakakis 2008), :func:`lp_weighted` / :func:`lp_achievable` / :func:`lp_optimum`, answers
the same questions exactly on small models (scipy's HiGHS) and serves as a test oracle.

Conventions (as in Storm): an objective ``Rmax [C]`` (or ``R [F phi]`` maximised) that is
infinite because an end component with positive reward is reachable is refused with an
error naming it; choices that make a minimised reward infinite are removed (they are never
Pareto optimal); ``R [F phi]`` counts the reward collected until phi is first reached.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError, ModelError, NumericalError, UnsupportedError
from ..models.model import Model
from ..models.scheduler import Scheduler
from . import graph
from .system import System

__all__ = [
    "MixtureScheduler",
    "MultiResult",
    "Objective",
    "RandomizedScheduler",
    "WorkModel",
    "achievable",
    "build_work_model",
    "evaluate_objectives",
    "lp_achievable",
    "lp_optimum",
    "lp_point",
    "lp_weighted",
    "optimum",
    "pareto_front",
    "weighted_optimum",
]

KINDS = ("until", "total", "cumulative", "reach_reward")
#: relative floor of every weight (keeps vertices Pareto optimal, breaks ties)
WEIGHT_FLOOR = 1e-7


@dataclass(frozen=True, eq=False)
class Objective:
    """One objective, without formulas.

    kind
        ``until`` (``P [phi U psi]``, with ``steps`` for ``U<=k``), ``total`` (``R [C]``),
        ``cumulative`` (``R [C<=steps]``) or ``reach_reward`` (``R [F psi]``: reward until
        psi is first reached).
    opt
        ``min`` or ``max`` (the direction that is better).
    phi, psi
        State masks (``phi`` defaults to all states).
    rewards
        Expected reward per row of the model (reward objectives).
    bound
        ``None`` for a ``=?`` objective, or ``(op, threshold)`` with op in
        ``>= > <= <`` for a constraint.
    name
        For messages (the PCTL text).
    """

    kind: str
    opt: str
    phi: np.ndarray | None = None
    psi: np.ndarray | None = None
    rewards: np.ndarray | None = None
    steps: int | None = None
    bound: tuple | None = None
    name: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InvalidArgumentError(f"unknown objective kind {self.kind!r}", parameter="kind")
        if self.opt not in ("min", "max"):
            raise InvalidArgumentError("opt must be 'min' or 'max'", parameter="opt")
        if self.bound is not None and self.bound[0] not in (">=", ">", "<=", "<"):
            raise InvalidArgumentError(f"bad bound {self.bound!r}", parameter="bound")

    @property
    def sign(self) -> float:
        return 1.0 if self.opt == "max" else -1.0


# ----------------------------------------------------------------------------- schedulers
@dataclass(frozen=True, eq=False)
class RandomizedScheduler:
    """A randomised memoryless scheduler: ``probs[r]`` is the probability of playing row r
    in its state (the probabilities of each state's rows sum to 1)."""

    probs: np.ndarray

    def distribution(self, model, state: int) -> dict:
        a, b = model.group_starts[state], model.group_starts[state + 1]
        return {int(i): float(p) for i, p in enumerate(self.probs[a:b]) if p > 0}

    def induced_matrix(self, model) -> sp.csr_matrix:
        W = sp.csr_matrix((self.probs, (model.row_state, np.arange(model.n_choices))),
                          shape=(model.n_states, model.n_choices))
        return (W @ model.transitions).tocsr()

    def row_weights(self, model) -> sp.csr_matrix:
        return sp.csr_matrix((self.probs, (model.row_state, np.arange(model.n_choices))),
                             shape=(model.n_states, model.n_choices))

    @property
    def deterministic(self) -> bool:
        return bool(((self.probs == 0) | (self.probs == 1)).all())

    def to_json(self) -> dict:
        nz = np.flatnonzero(self.probs)
        return {"kind": "randomized", "rows": nz.tolist(),
                "probabilities": self.probs[nz].tolist()}

    def __repr__(self) -> str:
        mixed = int(np.count_nonzero((self.probs > 0) & (self.probs < 1)))
        return (f"RandomizedScheduler({self.probs.size} rows, {mixed} played with a "
                f"probability strictly between 0 and 1)")


@dataclass(frozen=True, eq=False)
class MixtureScheduler:
    """Pick component j with probability ``weights[j]`` once, at the start, then follow it
    (each component a memoryless deterministic :class:`~mcadas.models.Scheduler`).  Its
    objective values are the weighted averages of the components' values."""

    weights: np.ndarray
    components: tuple

    def to_json(self) -> dict:
        return {"kind": "mixture", "weights": [float(x) for x in self.weights],
                "components": [c.to_json() for c in self.components]}

    def __repr__(self) -> str:
        w = ", ".join(f"{float(x):.6g}" for x in self.weights[:8])
        more = f", ... (+{len(self.weights) - 8} more)" if len(self.weights) > 8 else ""
        return (f"MixtureScheduler({len(self.components)} deterministic components, "
                f"weights {w}{more})")


# ----------------------------------------------------------------------------- work model
@dataclass(frozen=True, eq=False)
class WorkModel:
    """The model the objectives are total rewards on (the input model, or its product with
    the objectives' memory).

    ``mdp`` is an :class:`~mcadas.models.Mdp` (initial state 0 for products); ``R`` the
    reward of every row for every objective (rows x k); ``offset`` the value already
    collected in the initial state; ``state_of`` / ``memory_of`` the model state and memory
    of every work state (``memory_of`` is None without a product); ``memory`` describes
    the memory (``"counter"`` steps taken, capped; ``"bits"`` undecided objectives).
    """

    mdp: Model
    R: np.ndarray
    offset: np.ndarray
    sign: np.ndarray
    objectives: tuple
    state_of: np.ndarray
    memory_of: np.ndarray | None = None
    memory: dict = field(default_factory=dict)
    row_of: np.ndarray | None = None  # model row of every work row
    layers: object = None           # acyclic plan (or False when cyclic)
    quotient: object = None         # cyclic: neutral-EC quotient
    base: object = None             # the input model (exact rational re-computation)

    @property
    def k(self) -> int:
        return self.R.shape[1]

    @property
    def init(self) -> int:
        return int(self.mdp.initial_states[0])


def _closed(model, D):
    """Whether no row of a state in D leads outside D."""
    rows = D[model.row_state]
    return bool(graph.row_all(model, D)[rows].all())


def build_work_model(model, objectives) -> WorkModel:
    """Turn the objectives into total-reward objectives on the model or a product."""

    objectives = tuple(objectives)
    n = model.n_states
    if model.initial_states.size != 1:
        raise UnsupportedError("multi-objective queries need exactly one initial state "
                               f"(the model has {model.initial_states.size})")
    k = len(objectives)
    if k == 0:
        raise UnsupportedError("multi(...) needs at least one objective")
    true = np.ones(n, bool)
    need_bit = []
    K = 0
    for o in objectives:
        if o.kind == "until":
            phi = true if o.phi is None else o.phi
            D = o.psi | ~phi
            need_bit.append(not _closed(model, D))
        elif o.kind == "reach_reward":
            need_bit.append(not _closed(model, o.psi))
        else:
            need_bit.append(False)
        if o.kind in ("until", "cumulative") and o.steps is not None:
            if o.steps < 0:
                raise ModelError(f"{o.name}: step bound must be non-negative")
            K = max(K, int(o.steps))
    bits = [i for i in range(k) if need_bit[i]]
    if not bits and K == 0:
        return _finish(model, objectives, _rewards_plain(model, objectives),
                       np.arange(model.n_choices), np.arange(n), None, {})
    return _product(model, objectives, bits, K)


def _reward_rows(model, o):
    if o.rewards is None:
        raise ModelError(f"{o.name}: a reward objective needs rewards")
    r = np.asarray(o.rewards, float)
    if r.shape != (model.n_choices,):
        raise ModelError(f"{o.name}: rewards must have one entry per choice")
    if (r < 0).any():
        raise UnsupportedError(f"{o.name}: negative rewards are not supported")
    return r


def _rewards_plain(model, objectives):
    n = model.n_states
    P = model.transitions
    rs = model.row_state
    cols = []
    offset = np.zeros(len(objectives))
    for i, o in enumerate(objectives):
        if o.kind == "until":
            phi = np.ones(n, bool) if o.phi is None else o.phi
            live = (phi & ~o.psi)[rs]
            into = P @ o.psi.astype(float)
            cols.append(np.where(live, into, 0.0))
            offset[i] = float(o.psi[model.initial_states[0]])
        elif o.kind == "reach_reward":
            cols.append(np.where(o.psi[rs], 0.0, _reward_rows(model, o)))
        else:
            cols.append(_reward_rows(model, o))
    return np.stack(cols, axis=1), offset


def _group_rows(gs: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows of these states' choice groups, in order, and the position in ``states``
    of each row's state."""
    lengths = gs[states + 1] - gs[states]
    first = np.repeat(gs[states], lengths)
    rows = first + (np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths))
    return rows, np.repeat(np.arange(states.size), lengths)


# Above this many possible product keys the index is a sorted array, not a dense table.
_DENSE_INDEX_LIMIT = 60_000_000


class _KeyIndex:
    """Numbers product states (non-negative integer keys below ``size``) in the order they
    are first added: a dense table while it fits, otherwise sorted keys searched with numpy."""

    def __init__(self, size: int, first: np.ndarray):
        self.dense = size <= _DENSE_INDEX_LIMIT
        self.count = 0
        if self.dense:
            self.ids = np.full(size, -1, np.int64)
        else:
            self.keys = np.zeros(0, np.int64)
            self.ids = np.zeros(0, np.int64)
        self.add(first)

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """The id of each key, -1 where it has none."""
        if self.dense:
            return self.ids[keys]
        if self.keys.size == 0:
            return np.full(keys.size, -1, np.int64)
        pos = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
        return np.where(self.keys[pos] == keys, self.ids[pos], -1)

    def add(self, keys: np.ndarray) -> np.ndarray:
        """Number the keys not seen before (in increasing order) and return them."""
        keys = np.unique(keys)
        new = keys[self.lookup(keys) < 0]
        fresh = np.arange(self.count, self.count + new.size)
        if self.dense:
            self.ids[new] = fresh
        else:
            merged = np.concatenate([self.keys, new])
            order = np.argsort(merged, kind="stable")
            self.keys = merged[order]
            self.ids = np.concatenate([self.ids, fresh])[order]
        self.count += new.size
        return new


def _product(model, objectives, bits, K):
    """Reachable product of the model with a step counter 0..K (capped) and one
    "undecided" bit per objective in ``bits``; vectorised BFS layer by layer."""
    from ..models.model import Mdp

    n = model.n_states
    true = np.ones(n, bool)
    nb = len(bits)
    C = K + 1
    M = C * (1 << nb)
    s0 = int(model.initial_states[0])
    live_masks = []
    for i in bits:
        o = objectives[i]
        phi = true if o.phi is None else o.phi
        live_masks.append(phi & ~o.psi if o.kind == "until" else ~o.psi)

    # initial memory
    b0 = 0
    for j, lm in enumerate(live_masks):
        if lm[s0]:
            b0 |= 1 << j
    m0 = b0 * C
    P = model.transitions
    gs = model.group_starts
    live_arr = np.stack(live_masks, axis=1) if nb else np.zeros((n, 0), bool)
    pow2 = (1 << np.arange(nb)).astype(np.int64)

    def successors(states, mems):
        """Entries of all rows of the product states (states, mems): the rows, the row of
        each entry's owner, the model entries and the successor's product key."""
        rows, rowner = _group_rows(gs, states)
        ind, dat, owner = graph.gather_rows(P, rows)
        tm = mems[rowner[owner]]
        b = tm // C
        if nb:
            keep = (b[:, None] >> np.arange(nb)[None, :]) & 1
            b = ((keep & live_arr[ind]) * pow2).sum(axis=1)
        key = ind * M + b * C + np.minimum(tm % C + 1, K)
        return rows, rowner, ind, dat, owner, tm, key

    index = _KeyIndex(n * M, np.array([s0 * M + m0], np.int64))
    order_s = [np.array([s0])]
    order_m = [np.array([m0])]
    frontier_s, frontier_m = order_s[0], order_m[0]
    while frontier_s.size:
        new = index.add(successors(frontier_s, frontier_m)[-1])
        frontier_s, frontier_m = new // M, new % M
        order_s.append(frontier_s)
        order_m.append(frontier_m)
    ps = np.concatenate(order_s)
    pm = np.concatenate(order_m)
    N = ps.size

    # rows of the product: rows of each product state's model state, in order
    rows, rowner, ind, dat, owner, tm, key = successors(ps, pm)
    c = tm % C
    b = tm // C
    tgt = index.lookup(key)
    PP = sp.csr_matrix((dat, (owner, tgt)), shape=(rows.size, N))
    k = len(objectives)
    R = np.zeros((rows.size, k))
    offset = np.zeros(k)
    rs = model.row_state
    src_c = c  # counter at the source, per entry
    for i, o in enumerate(objectives):
        if o.kind in ("until",):
            phi = true if o.phi is None else o.phi
            if i in bits:
                j = bits.index(i)
                live_src = ((b >> j) & 1).astype(bool)
            else:
                live_src = (phi & ~o.psi)[rs[rows[owner]]]
            hit = live_src & o.psi[ind]
            if o.steps is not None:
                hit &= src_c + 1 <= o.steps
            R[:, i] = np.bincount(owner, weights=np.where(hit, dat, 0.0), minlength=rows.size)
            offset[i] = float(o.psi[s0])
        else:
            r = _reward_rows(model, o)[rows]
            rc = pm[rowner] % C
            if o.kind == "cumulative" and o.steps is not None:
                r = np.where(rc < o.steps, r, 0.0)
            elif o.kind == "reach_reward":
                if i in bits:
                    j = bits.index(i)
                    r = np.where(((pm[rowner] // C) >> j) & 1 == 1, r, 0.0)
                else:
                    r = np.where(o.psi[ps[rowner]], 0.0, r)
            R[:, i] = r
    labels = {}
    counts = np.bincount(rowner, minlength=N)
    al = None if model.action_labels is None else model.action_labels[rows]
    mdp = Mdp(PP, group_starts=np.concatenate([[0], np.cumsum(counts)]), initial_states=[0],
              labels=labels, action_labels=al)
    memory = {"counter": K, "bits": [objectives[i].name for i in bits]}
    return _finish(mdp, objectives, (R, offset), rows, ps, pm, memory, base=model)


def _finish(mdp, objectives, R_off, row_of, state_of, memory_of, memory, base=None):
    base = mdp if base is None else base
    R, offset = R_off
    sign = np.array([o.sign for o in objectives])
    R, allowed = _finite_rows(mdp, R, sign, objectives)
    if allowed is not None:
        mdp, R, state_of, memory_of = _restrict(mdp, R, allowed, state_of, memory_of)
        row_of = np.asarray(row_of)[mdp._mo_rows]
    return WorkModel(mdp, R, offset, sign, tuple(objectives), np.asarray(state_of),
                     None if memory_of is None else np.asarray(memory_of), memory,
                     np.asarray(row_of), base=base)


def _finite_rows(mdp, R, sign, objectives):
    """Refuse infinite maximised rewards; drop rows that make a minimised reward infinite.
    Returns (R, allowed rows or None)."""
    init = int(mdp.initial_states[0])
    reach = None
    for i, o in enumerate(objectives):
        if sign[i] > 0 and o.kind in ("total", "reach_reward") and (R[:, i] > 0).any():
            if reach is None:
                reach = _forward(mdp, np.ones(mdp.n_choices, bool))
            in_pos = _positive_ec_states(mdp, R[:, i] > 0)
            if (in_pos & reach).any():
                raise UnsupportedError(
                    f"objective {o.name or i}: the maximal expected reward is infinite (an "
                    f"end component with positive reward is reachable); like Storm, "
                    f"multi-objective queries need finite maximised rewards")
    mins = [i for i, o in enumerate(objectives)
            if sign[i] < 0 and o.kind in ("total", "reach_reward")]
    if not mins:
        return R, None
    rsum = R[:, mins].sum(axis=1)
    if not (rsum > 0).any():
        return R, None
    inf = _rmin_infinite(mdp, rsum)
    if inf[init]:
        names = ", ".join(objectives[i].name or str(i) for i in mins)
        raise UnsupportedError(f"objectives {names}: no scheduler keeps the minimised "
                               f"rewards finite (every scheduler collects infinite reward)")
    if not inf.any():
        return R, None
    bad = graph.row_any(mdp, inf)
    return R, ~bad


def _rmin_infinite(mdp, rewards):
    """The states where ``Rmin [C]`` of ``rewards`` is infinite, by graph analysis alone
    (as :func:`mcadas.engine.total_rewards` decides it, without the numerical solve): the
    value is finite iff some scheduler almost surely reaches the states that can avoid
    reward forever (the greatest fixpoint of "has a zero-reward row staying inside")."""
    positive = rewards > 0
    zero = np.ones(mdp.n_states, bool)
    while True:
        ok_rows = ~positive & graph.row_all(mdp, zero)
        new = zero & graph.group_any(mdp, ok_rows)
        if (new == zero).all():
            break
        zero = new
    return ~graph.prob1e(mdp, np.ones(mdp.n_states, bool), zero)


def _positive_ec_states(mdp, positive_rows):
    rs = mdp.row_state
    label, internal = graph.maximal_end_components(mdp, np.ones(mdp.n_states, bool))
    pos = np.zeros(max(int(label.max()) + 1, 1), bool)
    pos[label[rs[internal & positive_rows]]] = True
    in_pos = (label >= 0) & pos[np.maximum(label, 0)]
    # states that can reach such a component
    return graph.back_reach(mdp, in_pos)


def _forward(mdp, allowed_rows):
    """States reachable from the initial state using ``allowed_rows``."""
    P = mdp.transitions
    gs = mdp.group_starts
    seen = np.zeros(mdp.n_states, bool)
    f = np.asarray(mdp.initial_states, np.int64)
    seen[f] = True
    while f.size:
        lengths = gs[f + 1] - gs[f]
        rows = np.repeat(gs[f], lengths) + (
            np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths))
        rows = rows[allowed_rows[rows]]
        ind = graph.gather_rows(P, rows)[0]
        ind = np.unique(ind[~seen[ind]])
        seen[ind] = True
        f = ind
    return seen


def _restrict(mdp, R, allowed, state_of, memory_of):
    """Keep the allowed rows and the states reachable with them (renumbered, initial 0)."""
    from ..models.model import Mdp

    reach = _forward(mdp, allowed)
    rows = allowed & reach[mdp.row_state]
    # renumber: initial first
    init = int(mdp.initial_states[0])
    keep = np.flatnonzero(reach)
    keep = np.concatenate([[init], keep[keep != init]])
    new = np.full(mdp.n_states, -1, np.int64)
    new[keep] = np.arange(keep.size)
    rsel = np.flatnonzero(rows)
    order = np.argsort(new[mdp.row_state[rsel]], kind="stable")
    rsel = rsel[order]
    sub = mdp.transitions[rsel].tocsr()
    sub = sp.csr_matrix((sub.data, new[sub.indices], sub.indptr), shape=(rsel.size, keep.size))
    counts = np.bincount(new[mdp.row_state[rsel]], minlength=keep.size)
    al = None if mdp.action_labels is None else mdp.action_labels[rsel]
    m2 = Mdp(sub, group_starts=np.concatenate([[0], np.cumsum(counts)]), initial_states=[0],
             action_labels=al)
    object.__setattr__(m2, "_mo_rows", rsel)       # parent rows of the kept rows
    return (m2, R[rsel], np.asarray(state_of)[keep],
            None if memory_of is None else np.asarray(memory_of)[keep])


# ----------------------------------------------------------------------------- oracle
def _plan(work: WorkModel):
    """The acyclic layer plan of the work model (the engine's :class:`LayerPlan`, shared
    with the batched reachability pass through the model's cache), or False if cyclic."""
    if work.layers is None:
        from .acyclic import layer_plan
        from .system import make_system
        mdp = work.mdp
        plan = mdp.__dict__.get("_acyclic_plan")
        if plan is None:
            n = mdp.n_states
            system = make_system(mdp, np.ones(n, bool), np.zeros(n))
            # Kahn's peeling decides acyclicity and gives the fewest layers in one go; the
            # compiled SCC test of acyclic_layers would first import scipy.sparse.csgraph,
            # which pulls in scipy.linalg (0.2-0.3 s of a cold call)
            A = system.A
            own = system.row_state[graph.nnz_rows(A)]
            off = A.indices != own
            layers = graph.peel_layers(system.m, own[off], A.indices[off])
            plan = False if (layers < 0).any() else layer_plan(system, layers)
            object.__setattr__(mdp, "_acyclic_plan", plan)
        object.__setattr__(work, "layers", plan)
    return work.layers


def _blocks(plan):
    """Per layer: (a, b, first sorted row of each state, the states, rows per state, the
    layer's rows of the matrix, their denominators, the positions of rows that only loop
    or None); sliced once per plan, every later pass reuses them."""
    blocks = plan.__dict__.get("_mo_blocks")
    if blocks is None:
        blocks = []
        for a, b in plan.bounds:
            owners = plan.owner[a:b]
            starts = np.flatnonzero(np.concatenate([[True], owners[1:] != owners[:-1]]))
            den = plan.den[a:b]
            dead = np.flatnonzero(den <= 0)
            blocks.append((a, b, starts, owners[starts], np.diff(np.append(starts, b - a)),
                           plan.A[a:b], den, dead if dead.size else None))
        object.__setattr__(plan, "_mo_blocks", blocks)
    return blocks


def _floor(w):
    w = np.asarray(w, float)
    w = np.maximum(w, 0.0)
    s = w.max()
    if s <= 0:
        raise InvalidArgumentError("weight vector must have a positive entry", parameter="w")
    w = w / s
    return np.maximum(w, WEIGHT_FLOOR)


def weighted_optimum(work: WorkModel, w):
    """``max_sigma w . y`` (max space) with a deterministic memoryless optimal scheduler.

    Returns ``(point, choice, value)``: the objective values (original units, including the
    initial offset) of the scheduler, its local choice per work state, and the weighted
    optimum ``w . (sign * point)``.  Exact up to rounding (acyclic pass or policy iteration
    with sparse LU)."""
    return weighted_optima(work, [w])[0]


def weighted_optima(work: WorkModel, weights):
    """:func:`weighted_optimum` for several weight vectors; on acyclic models all of them
    in one backward pass."""
    return [(p, ch, v) for p, ch, v, _, _, _ in _weighted_certified(work, weights)]


def _weighted_certified(work: WorkModel, weights):
    """Per weight vector ``(point, choice, value, err, upper, note)``: the objective values
    of a deterministic optimal scheduler and its choices, the weighted value
    ``w . (sign * point)``, a certified componentwise error ``err`` of ``point`` (the true
    values lie in ``point +- err``), a certified upper bound ``upper`` of the weighted
    optimum over all schedulers (None when none could be certified) and a note.

    Acyclic models: the exact backward pass (``err = 0``; rounding is allowed for by the
    callers).  Cyclic models: policy iteration with sparse LU, then (a) the objectives under
    the policy with the a-posteriori certificate of the LU solution (``|x* - x| <= |r|_max *
    (I - A)^-1 1``), falling back to interval iteration from Baier et al.'s bound, and (b)
    the optimality of the policy checked with the shared Bellman operator: an upper vector
    ``u >= x`` with ``Phi(u) <= u`` bounds the optimum by Park induction (the quotient's
    fixpoint is unique: every end component left has a negative weighted reward), falling
    back to interval iteration from the ideal point when the objectives are probabilities."""
    W = np.array([_floor(w) for w in weights])            # n_w x k
    WS = (W * work.sign).T                                 # k x n_w
    plan = _plan(work)
    out = []
    if plan is not False:
        X, choice = _acyclic_pass(plan, work.R, WS)        # n x n_w x k, n x n_w
        for j in range(W.shape[0]):
            point = X[work.init, j] + work.offset
            value = float(np.dot(WS[:, j], point))
            out.append((point, choice[:, j].copy(), value, np.zeros(work.k), value, None))
        return out
    for j in range(W.shape[0]):
        X, choice, err, upper, note = _cyclic_solve(work, WS[:, j])
        point = X[work.init] + work.offset
        out.append((point, choice, float(np.dot(WS[:, j], point)), err[work.init], upper,
                    note))
    return out


def _acyclic_pass(plan, R, WS):
    """The layered backward sweep of :mod:`mcadas.engine.acyclic` for the weighted rewards
    ``R @ WS`` (one column per weight vector), carrying along the k objective values of the
    chosen rows (so each vertex comes out of the same pass).  Rows that only loop on their
    state pay ``rho * inf``."""
    n = plan.m
    k = R.shape[1]
    nw = WS.shape[1]
    X = np.zeros((n, nw, k))
    x = np.zeros((n, nw))
    choice = np.zeros((n, nw), np.int64)
    Rp = R[plan.order]
    # rows x n_w; column by column: a (rows x k) @ (k x n_w) BLAS product with k, n_w <= 4
    # spends most of its time starting threads (0.7-1 s for 10^6 rows on a loaded machine)
    rho = Rp[:, 0, None] * WS[0][None, :]
    for i in range(1, k):
        rho += Rp[:, i, None] * WS[i][None, :]
    cols = np.arange(nw)[None, :]
    for a, b, starts, states, lens, Ab, den, dead in _blocks(plan):
        with np.errstate(divide="ignore", invalid="ignore"):
            val = (Ab @ x + rho[a:b]) / den[:, None]
            V = ((Ab @ X.reshape(n, nw * k)).reshape(b - a, nw, k)
                 + Rp[a:b][:, None, :]) / den[:, None, None]
        if dead is not None:
            r = rho[a:b][dead]
            val[dead] = np.where(r > 0, np.inf, np.where(r < 0, -np.inf, 0.0))
            V[dead] = np.where(Rp[a:b][dead] > 0, np.inf, 0.0)[:, None, :]
        red = np.maximum.reduceat(val, starts, axis=0)     # states x n_w
        hit = val >= np.repeat(red, lens, axis=0)
        idx = np.where(hit, np.arange(b - a)[:, None], b - a)
        first = np.minimum.reduceat(idx, starts, axis=0)   # states x n_w
        x[states] = red
        X[states] = V[first, cols]
        choice[states] = plan.order[a + first] - plan.gs[states][:, None]
    return X, choice


def _quotient(work: WorkModel):
    """Collapse the neutral end components (no reward in any objective) once."""
    if work.quotient is None:
        from .solvers import collapse_end_components
        from .system import make_system
        n = work.mdp.n_states
        system = make_system(work.mdp, np.ones(n, bool), np.zeros(n))
        zero = ~(work.R != 0).any(axis=1)
        q, new_id, lab, internal = collapse_end_components(system, zero, stop_rows=True)
        object.__setattr__(work, "quotient", (system, q, new_id, lab, internal))
    return work.quotient


def _cyclic_solve(work: WorkModel, ws):
    """Policy iteration on the neutral-EC quotient for the weights ``ws`` (max space);
    returns ``(X, choice, err, upper, note)`` (see :func:`_weighted_certified`)."""
    from .env import SolverEnv
    from .solvers import policy_iteration, proper_policy

    system, q, new_id, lab, internal = _quotient(work)
    valid = q.rows >= 0
    Rq = np.where(valid[:, None], work.R[np.maximum(q.rows, 0)], 0.0)
    rho = Rq @ ws
    qs = System(q.A, rho, q.gs, q.states, q.rows, q.closed, q.offdiag, q.leave)
    ch0 = proper_policy(qs)
    _, ch, _ = policy_iteration(qs, "max", ch0, SolverEnv(method="policy"))
    rows = qs.gs[:-1] + ch
    Xq, errq, note = _certified_policy_values(qs, rows, Rq[rows])
    upper, note2 = _certified_upper(work, qs, Xq @ ws - errq @ np.abs(ws), ws, new_id)
    X = Xq[new_id]
    choice = _lift_choice(work, system, qs, new_id, lab, internal, ch)
    notes = "; ".join(x for x in (note, note2) if x) or None
    return X, choice, errq[new_id], upper, notes


def _certified_policy_values(qs: System, rows, B):
    """Values of the policy playing ``rows`` for the reward columns ``B`` (sparse LU) with a
    certified componentwise error (the a-posteriori bound of
    :func:`mcadas.engine.solvers.linear_solve`, per column); when the certificate is not
    trustworthy, sound interval iteration per column.  Returns ``(X, err, note)``."""
    import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up

    from .solvers import UNIT_ROUNDOFF

    m = qs.m
    k = B.shape[1]
    A = qs.A[rows].tocsr()
    M = (sp.identity(m, format="csr") - A).tocsr()
    try:
        lu = spla.splu(M.tocsc())
        X = lu.solve(np.ascontiguousarray(B))
        w = lu.solve(np.ones(m))
    except RuntimeError as e:  # pragma: no cover - proper policies give regular systems
        raise NumericalError(f"policy evaluation failed: {e}") from None
    if X.ndim == 1:
        X = X[:, None]
    ok = np.isfinite(X).all() and np.isfinite(w).all() and (w >= 0).all() \
        and UNIT_ROUNDOFF * float(w.max(initial=0.0)) < 0.01
    if ok:
        r = B - M @ X
        nnz = int(np.diff(M.indptr).max(initial=1))
        pad = (nnz + 2) * UNIT_ROUNDOFF * (abs(M) @ np.abs(X) + np.abs(B))
        rmax = (np.abs(r) + pad).max(axis=0) if m else np.zeros(k)
        err = rmax[None, :] * w[:, None] * 1.02 + 2 * UNIT_ROUNDOFF * np.abs(X)
        return X, err, None
    return (*_interval_policy_values(qs, rows, B),
            "policy values certified by interval iteration (the LU certificate failed)")


def _interval_policy_values(qs: System, rows, B):
    """Sound values of a proper policy by interval iteration per reward column (from 0 and
    Baier et al.'s upper bound): ``(midpoint, radius)``."""
    from .env import SolverEnv
    from .solvers import baier_upper_bound, interval_iteration

    m = qs.m
    X = np.zeros((m, B.shape[1]))
    E = np.zeros_like(X)
    env = SolverEnv(precision=1e-12, relative=False)
    for i in range(B.shape[1]):
        sub = System(qs.A[rows], B[:, i], np.arange(m + 1), qs.states, qs.rows[rows],
                     qs.closed[rows], qs.offdiag[rows], qs.leave[rows])
        hi = baier_upper_bound(sub)
        lo_v, up_v, _ = interval_iteration(sub, None, np.zeros(m), np.full(m, hi), env)
        X[:, i] = (lo_v + up_v) / 2
        E[:, i] = (up_v - lo_v) / 2
    return X, E


def _certified_upper(work, qs: System, lower, ws, new_id):
    """A certified upper bound of the weighted optimum at the initial state (max space,
    offset included), or None; and a note when the fallback was needed.

    ``lower`` is a sound lower bound of the optimum on the quotient (the policy's certified
    value).  :func:`mcadas.engine.solvers.certify` searches ``u >= lower`` with
    ``Phi(u) <= u`` for the shared Bellman operator (Park induction), first within a tiny
    gap, then wider ones.  Fallback: interval iteration from ``lower`` and the ideal point
    ``sum of the positive weights`` (every maximised objective a probability, at most 1)."""
    from .env import SolverEnv
    from .solvers import certify, interval_iteration

    init = int(new_id[work.init])
    off = float(ws @ work.offset)
    scale = max(1.0, float(np.abs(lower).max(initial=0.0)))
    for eps in (1e-10, 1e-8, 1e-6):
        env = SolverEnv(precision=eps * scale, relative=False)
        got = certify(qs, "max", lower, env, sound_lower=True)
        if got is not None:
            return float(got[1][init]) + off, None
    probs = all(o.kind == "until" for i, o in enumerate(work.objectives) if ws[i] > 0)
    if probs:
        hi = float(ws[ws > 0].sum())
        try:
            _, up_v, _ = interval_iteration(qs, "max", lower, np.full(qs.m, hi),
                                            SolverEnv(precision=1e-9 * scale,
                                                      relative=False))
            return float(up_v[init]) + off, ("weighted optimum certified by interval "
                                             "iteration (the Bellman check failed)")
        except NumericalError:
            pass
    return None, ("the weighted optimum could not be certified for one weight vector: no "
                  "outer halfspace from it")


def _lift_choice(work, system, q, new_id, lab, internal, qchoice):
    """A choice per work state from the quotient's choice: in a collapsed end component the
    state owning the chosen exit row plays it, the others move towards it over internal
    rows; with the "stay" row every state plays an internal row."""
    mdp = work.mdp
    n = mdp.n_states
    gs = mdp.group_starts
    qrow = q.gs[:-1] + qchoice
    parent = q.rows[qrow]                     # system row (= mdp row), or -1 (stay)
    choice = np.zeros(n, np.int64)
    non = lab < 0 if lab is not None else np.ones(n, bool)
    p_non = parent[new_id[non]]
    choice[non] = p_non - gs[:-1][non]
    if lab is None:
        return choice
    inmec = ~non
    p = parent[new_id]
    owner_ok = inmec & (p >= 0) & (mdp.row_state[np.maximum(p, 0)] == np.arange(n))
    internal_rows = np.zeros(mdp.n_choices, bool)
    internal_rows[system.rows[internal]] = True
    stay_first = graph.group_first(mdp, internal_rows)
    stay = np.where(stay_first >= 0, stay_first - gs[:-1], 0)
    choice = np.where(owner_ok, np.maximum(p, 0) - gs[:-1], np.where(inmec, stay, choice))
    # states of an exiting component that do not own the exit move towards an owner
    exiting = np.zeros(n, bool)
    exiting[inmec] = (p[inmec] >= 0)
    movers = exiting & ~owner_ok
    if movers.any():
        _, dist = graph.back_reach(mdp, owner_ok, internal_rows, distances=True)
        big = np.iinfo(np.int64).max // 2
        d = np.where(dist < 0, big, dist)
        P = mdp.transitions
        rowmin = np.minimum.reduceat(d[P.indices], P.indptr[:-1])
        rs = mdp.row_state
        good = internal_rows & movers[rs] & (rowmin == d[rs] - 1)
        first = graph.group_first(mdp, good)
        choice = np.where(movers & (first >= 0), first - gs[:-1], choice)
    return choice


# ----------------------------------------------------------------------------- evaluation
def induced_chain(mdp, scheduler):
    """Transition matrix (states x states) of the chain a deterministic (choice array),
    randomised or mixture-free scheduler induces, and the expected reward rows mapping
    (states x rows)."""
    if isinstance(scheduler, RandomizedScheduler):
        W = scheduler.row_weights(mdp)
    else:
        ch = np.asarray(getattr(scheduler, "choices", scheduler), np.int64)
        rows = mdp.group_starts[:-1] + ch
        W = sp.csr_matrix((np.ones(mdp.n_states), (np.arange(mdp.n_states), rows)),
                          shape=(mdp.n_states, mdp.n_choices))
    return (W @ mdp.transitions).tocsr(), W


def evaluate_objectives(work: WorkModel,
                        scheduler: Scheduler | RandomizedScheduler | MixtureScheduler | np.ndarray
                        ) -> np.ndarray:
    """The objective values (original units) at the initial state under a deterministic or
    randomised memoryless scheduler of the work model (or a :class:`MixtureScheduler`),
    each by its own exact chain computation (independent of the optimiser)."""
    if isinstance(scheduler, MixtureScheduler):
        return sum((float(l) * evaluate_objectives(work, c)
                    for l, c in zip(scheduler.weights, scheduler.components)),
                   np.zeros(work.k))
    from ..models.model import Dtmc
    from . import total_rewards

    Pc, W = induced_chain(work.mdp, scheduler)
    chain = Dtmc(Pc, initial_states=[work.init])
    out = np.zeros(work.k)
    for i in range(work.k):
        r = W @ work.R[:, i]
        out[i] = total_rewards(chain, r).values[work.init] + work.offset[i]
    return out


def expected_visits(mdp, scheduler, init) -> np.ndarray:
    """Expected number of visits of every state from ``init`` under a memoryless scheduler
    (inf for recurrent states)."""
    Pc, _ = induced_chain(mdp, scheduler)
    n = mdp.n_states
    lab = graph.bscc_labels(_ChainView(Pc))
    trans = lab < 0
    nu = np.zeros(n)
    idx = np.flatnonzero(trans)
    if idx.size:
        Q = Pc[idx][:, idx]
        e = np.zeros(idx.size)
        pos = np.searchsorted(idx, init)
        if pos < idx.size and idx[pos] == init:
            e[pos] = 1.0
            M = (sp.identity(idx.size, format="csc") - Q.T.tocsc()).tocsc()
            import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up
            nu[idx] = spla.splu(M).solve(e)
    reach = graph.back_reach(_ChainView(Pc.T.tocsr(), transpose=True), _onehot(n, init))
    nu[(~trans) & reach] = np.inf
    return nu


def _onehot(n, i):
    m = np.zeros(n, bool)
    m[i] = True
    return m


class _ChainView:
    """Adapter: a states x states matrix as a model for the graph functions."""

    def __init__(self, P, transpose=False):
        self.transitions = P
        n = P.shape[0]
        self.group_starts = np.arange(n + 1)
        self.row_state = np.arange(n)
        self.n_states = n
        self.n_choices = n
        self._tp = transpose

    @property
    def transposed(self):
        return self.transitions.T.tocsr()


def mixture_to_randomized(work: WorkModel, mixture: MixtureScheduler
                          ) -> RandomizedScheduler | None:
    """The randomised memoryless scheduler with the mixture's expected visit counts
    (so the same objective values), or None when some component stays forever in a state
    with several choices (then only the mixture realises the point)."""
    mdp = work.mdp
    gs = mdp.group_starts
    num = np.zeros(mdp.n_choices)
    multi = np.diff(gs) > 1
    for lam, comp in zip(mixture.weights, mixture.components):
        if lam <= 0:
            continue
        ch = np.asarray(getattr(comp, "choices", comp))
        nu = expected_visits(mdp, ch, work.init)
        if np.isinf(nu[multi]).any():
            return None
        nu = np.where(multi, nu, 0.0)        # single-choice states need no weights
        np.add.at(num, gs[:-1] + ch, lam * nu)
    tot = np.add.reduceat(num, gs[:-1])
    probs = np.zeros(mdp.n_choices)
    has = tot > 0
    rs = mdp.row_state
    probs = np.where(has[rs], num / np.where(tot[rs] > 0, tot[rs], 1.0), 0.0)
    # unvisited states: the first component's choice
    first = np.asarray(getattr(mixture.components[0], "choices", mixture.components[0]))
    fill = np.flatnonzero(~has)
    probs[gs[fill] + first[fill]] = 1.0
    return RandomizedScheduler(probs)


# ----------------------------------------------------------------------------- geometry
class _Approx:
    """Inner points (max space) with their schedulers, and outer halfspaces."""

    def __init__(self, work: WorkModel):
        self.work = work
        self.points: list[np.ndarray] = []      # max space
        self.raw: list[np.ndarray] = []         # original units
        self.choices: list[np.ndarray] = []
        self.halfspaces: list[tuple[np.ndarray, float]] = []
        self.radius: list[float] = []          # numerical error of each point (max space)
        self.errors: list[np.ndarray] = []     # certified error per objective of each point
        self.notes: list[str] = []
        self.queries = 0

    def tolerance(self, c=None) -> float:
        """How close to the front a bound point counts as a tie: the rounding of the
        points and halfspaces plus the largest numerical error of a point."""
        Y = np.array(self.points)
        scale = max(1.0, float(np.abs(Y).max()))
        if c is not None:
            cf = np.asarray(c, float)
            cf = cf[np.isfinite(cf)]
            if cf.size:
                scale = max(scale, float(np.abs(cf).max()))
        return 4e-12 * scale * Y.shape[1] + 2 * max(self.radius, default=0.0)

    def margin(self, c=None) -> float:
        """By how much a mixture of the points must beat a bound to meet it soundly: the
        rounding of the mixture (the points themselves are certified corners)."""
        Y = np.array(self.points)
        scale = max(1.0, float(np.abs(Y).max()))
        return 1e-14 * scale * Y.shape[1]

    def query(self, w):
        return self.query_many([w])[0]

    def query_many(self, ws):
        from ..models.scheduler import Scheduler

        out = []
        for w, (point, choice, value, err, upper, note) in zip(
                ws, _weighted_certified(self.work, ws)):
            wf = _floor(w)
            # the certified corner of the vertex: worse by its numerical error in every
            # objective (max space), so the inner approximation stays achievable
            y = self.work.sign * point - err
            scale = max(1.0, float(np.abs(y).max()))
            if note and note not in self.notes:
                self.notes.append(note)
            if upper is not None:
                self.halfspaces.append((wf, upper + 1e-12 * scale * wf.sum()))
            self.queries += 1
            out.append(y)
            if self.points and (np.abs(np.array(self.points) - y).max(axis=1)
                                <= 1e-13 * scale).any():
                continue
            self.points.append(y)
            self.raw.append(self.work.sign * y)
            self.choices.append(Scheduler(choice))
            gap = 0.0 if upper is None else max(float(upper) - float(wf @ y), 0.0)
            self.radius.append(max(float(err.max(initial=0.0)), gap / float(wf.sum())))
            self.errors.append(err)
        return out

    # inner facets: rows (n, off) with n >= 0, n . y <= off on the inner set
    def facets(self, low):
        Y = np.array(self.points)
        k = Y.shape[1]
        if len(Y) == 1:
            return np.eye(k), Y[0].copy()
        import itertools
        pts = []
        for mask in itertools.product((False, True), repeat=k):
            m = np.array(mask)
            Z = Y.copy()
            Z[:, m] = low[m]
            pts.append(Z)
        Z = np.unique(np.concatenate(pts), axis=0)
        span = Z.max(axis=0) - Z.min(axis=0)
        if k == 2:
            return _facets_2d(Y, low)
        from scipy.spatial import ConvexHull, QhullError
        try:
            hull = ConvexHull(Z / np.where(span > 0, span, 1.0))
        except QhullError:
            return np.eye(k), Y.max(axis=0)
        N = hull.equations[:, :k] / np.where(span > 0, span, 1.0)
        off = -hull.equations[:, k]
        up = (N >= -1e-12).all(axis=1) & (N.sum(axis=1) > 1e-12)
        N = np.maximum(N[up], 0.0)
        off = off[up]
        s = N.sum(axis=1)
        return N / s[:, None], off / s

    def outer_vertices(self, low, high):
        k = len(low)
        H = np.array([np.append(w, -c) for w, c in self.halfspaces])
        box_lo = np.hstack([-np.eye(k), low[:, None]])
        H = np.vstack([H, box_lo])
        if k == 2:
            W = np.array([w for w, _ in self.halfspaces])
            if (W > 0).all():
                return _envelope_2d(W, np.array([c for _, c in self.halfspaces]), low)
            return _vertices_2d(H)
        from scipy.spatial import HalfspaceIntersection, QhullError
        inner = low + 0.25 * (np.array(self.points).min(axis=0) - low)
        try:
            hs = HalfspaceIntersection(H, inner)
        except QhullError:
            return np.array(self.points)
        return hs.intersections

    def distance(self, V, low):
        """(max distance, index of the farthest vertex, facet normal for it)."""
        N, off = self.facets(low)
        D = (V @ N.T - off[None, :])          # facets normalised to sum(n) = 1
        d = D.max(axis=1)
        j = int(np.argmax(d))
        f = int(np.argmax(D[j]))
        return float(d[j]), j, N[f]

    def directions(self, V, low, eps, limit):
        """The normals of the inner facets farthest from the outer vertices that are more
        than ``eps`` away (the farthest vertex first; at most ``limit``, distinct)."""
        N, off = self.facets(low)
        D = (V @ N.T - off[None, :])
        d = D.max(axis=1)
        far = np.argsort(-d)
        out = []
        seen = set()
        for j in far:
            if d[j] <= eps or len(out) >= limit:
                break
            f = int(np.argmax(D[j]))
            if f in seen:
                continue
            seen.add(f)
            out.append(N[f])
        return float(d.max()), out

    def box(self):
        """Lower corner of the region the approximations are compared in (below every
        point; the halfspaces bound it from above)."""
        Y = np.array(self.points)
        return Y.min(axis=0) - 1.0, Y.max(axis=0)


def _facets_2d(Y, low):
    """Upper-right hull facets of 2-d points (n >= 0, sum n = 1, n . y <= off)."""
    order = np.lexsort((-Y[:, 1], -Y[:, 0]))      # x descending, then y descending
    P = Y[order]
    # keep the Pareto-maximal staircase, then its concave hull
    front = []
    best_y = -np.inf
    for p in P:
        if p[1] > best_y + 0.0:
            front.append(p)
            best_y = p[1]
    hull = []
    for p in front:                                 # x descending, y ascending
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
            if cross <= 0:    # b lies on or below segment a-p: not a hull vertex
                hull.pop()
            else:
                break
        hull.append(p)
    H = np.array(hull)
    N = [np.array([1.0, 0.0])]
    off = [H[0, 0]]
    for a, b in itertools.pairwise(H):
        nrm = np.array([b[1] - a[1], a[0] - b[0]])   # >= 0 for x desc, y asc
        s = nrm.sum()
        if s <= 0:
            continue
        nrm = nrm / s
        N.append(nrm)
        off.append(float(nrm @ a))
    N.append(np.array([0.0, 1.0]))
    off.append(H[-1, 1])
    return np.array(N), np.array(off)


def _envelope_2d(W, v, low):
    """Vertices of the 2-d polygon ``{y >= low, W y <= v}`` for normals ``W > 0`` in
    O(H log H): the upper boundary ``y1 = min_h (v_h - W_h0 y0) / W_h1`` is the lower
    envelope of lines, kept on a stack sorted by slope (the convex hull trick), cut at
    ``y0 = low0`` and ``y1 = low1``; the corner ``low`` is included."""
    b = -W[:, 0] / W[:, 1]
    a = v / W[:, 1]
    order = np.lexsort((a, -b))           # slope descending, then intercept ascending
    lines: list[int] = []
    for i in order.tolist():
        if lines and b[lines[-1]] == b[i]:
            continue                      # parallel with an intercept at least as large
        while len(lines) >= 2:
            p, q = lines[-2], lines[-1]
            if (a[i] - a[p]) / (b[p] - b[i]) <= (a[q] - a[p]) / (b[p] - b[q]):
                lines.pop()               # q is never the lowest
            else:
                break
        lines.append(i)
    L = np.array(lines)
    xs = (a[L[1:]] - a[L[:-1]]) / (b[L[:-1]] - b[L[1:]])
    right = float(np.min((v - W[:, 1] * low[1]) / W[:, 0]))
    left_y = float(np.min(a + b * low[0]))
    pts = [(low[0], low[1]), (low[0], left_y), (right, low[1])]
    inside = (xs > low[0]) & (xs < right)
    for x, j in zip(xs[inside], np.flatnonzero(inside)):
        pts.append((float(x), float(a[L[j]] + b[L[j]] * x)))
    V = np.array(pts)
    if left_y < low[1] or right < low[0]:
        V = V[:1]
    return np.unique(np.round(V, 12), axis=0)


def _vertices_2d(H):
    """Vertices of the 2-d polygon {y : H[:, :2] y + H[:, 2] <= 0} (bounded)."""
    A = H[:, :2]
    c = -H[:, 2]
    i, j = np.triu_indices(len(A), 1)
    det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
    ok = np.abs(det) > 1e-15
    i, j, det = i[ok], j[ok], det[ok]
    x = (c[i] * A[j, 1] - A[i, 1] * c[j]) / det
    y = (A[i, 0] * c[j] - c[i] * A[j, 0]) / det
    V = np.stack([x, y], axis=1)
    feas = (V @ A.T <= c[None, :] + 1e-10 * (1.0 + np.abs(c[None, :]))).all(axis=1)
    V = V[feas]
    return np.unique(np.round(V, 12), axis=0)


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class MultiResult:
    """Result of a multi-objective computation (original objective units).

    kind
        ``pareto``, ``achievability`` or ``numerical``.
    value
        Achievability: bool; numerical: the optimum (best lower estimate for max, upper for
        min, i.e. a value some returned scheduler achieves), or the string ``"infeasible"``.
    lower, upper
        Guaranteed bounds of a numerical optimum.
    pareto
        Inner vertices (n_points x k), each achieved by ``schedulers[i]``: on cyclic models
        the certified corner (the scheduler's values made worse by their certified error
        ``vertex_error``), so every vertex is achievable.
    outer
        Vertices of the outer approximation (clipped to the box spanned by the front); its
        halfspaces are certified upper bounds of the weighted optima.
    error
        Distance of the outer to the inner approximation (absolute); it includes the
        vertices' numerical error (the corners and the certified halfspaces are apart by
        it).
    vertex_error
        Certified error per vertex and objective (0 from the exact acyclic pass).
    work, full_work
        The work model of the reported objectives, and of all of them (a Pareto query with
        constraints reports the ``=?`` objectives; its schedulers are mixtures on the same
        model, ``evaluate_objectives(full_work, s)`` re-checks the constraints too).
    scheduler
        For numerical/achievability queries: a scheduler achieving ``value`` (mixture).
    """

    kind: str
    value: object
    lower: float | None
    upper: float | None
    pareto: np.ndarray
    outer: np.ndarray
    error: float
    schedulers: tuple
    scheduler: object
    work: WorkModel
    queries: int
    accuracy: str = "bounded"
    notes: tuple = ()
    halfspaces: tuple = ()      # (w, c): w . (sign * x) <= c for every scheduler
    precision: float | None = None   # the precision the computation was asked for
    vertex_error: np.ndarray | None = None   # certified numerical error of each vertex
    full_work: WorkModel | None = None       # all objectives, constraints included

    def contains_outer(self, x, tol: float = 1e-9) -> bool:
        """Whether the point ``x`` (objective units) satisfies every outer halfspace."""
        y = self.work.sign * np.asarray(x, float)
        return all(float(w @ y) <= c + tol for w, c in self.halfspaces)

    def achieve(self, x):
        """A :class:`MixtureScheduler` of the vertex schedulers whose values are at least as
        good as ``x`` (objective units) in every objective, or None if ``x`` lies outside
        the inner approximation (Pareto queries)."""
        from scipy.optimize import linprog

        if not self.schedulers:
            return None
        Y = self.pareto * self.work.sign
        y = self.work.sign * np.asarray(x, float)
        m = Y.shape[0]
        res = linprog(np.zeros(m), A_ub=-Y.T, b_ub=-y, A_eq=np.ones((1, m)), b_eq=[1.0],
                      bounds=(0, None), method="highs")
        if res.status != 0:
            return None
        lam = np.maximum(res.x, 0)
        keep = np.flatnonzero(lam > 1e-12)
        return MixtureScheduler(lam[keep] / lam[keep].sum(),
                                tuple(self.schedulers[i] for i in keep))

    def inner_distance(self, x) -> float:
        """How far ``x`` (objective units) lies outside the inner approximation: the
        smallest t such that ``x`` worsened by t in every objective is achieved by a
        mixture of the vertices (t <= 0 inside)."""
        from scipy.optimize import linprog

        Y = self.pareto * self.work.sign
        y = self.work.sign * np.asarray(x, float)
        m, k = Y.shape
        # min t  s.t.  sum(l) = 1, l >= 0, Y^T l >= y - t
        c = np.zeros(m + 1)
        c[-1] = 1.0
        A = np.hstack([-Y.T, -np.ones((k, 1))])
        res = linprog(c, A_ub=A, b_ub=-y, A_eq=np.append(np.ones(m), 0)[None, :], b_eq=[1],
                      bounds=[(0, None)] * m + [(None, None)], method="highs")
        return float(res.x[-1])


def _to_raw(work, Y):
    Y = np.asarray(Y, float)
    return Y * work.sign if Y.size else Y.reshape(0, work.k)


def _finish_result(kind, approx: _Approx, err, value=None, lower=None, upper=None,
                   scheduler=None, notes=(), accuracy="bounded", precision=None):
    work = approx.work
    raw = np.array(approx.raw) if approx.raw else np.zeros((0, work.k))
    if approx.points:
        low, high = approx.box()
        V = approx.outer_vertices(low, high)
    else:
        V = np.zeros((0, work.k))
    # the outer vertices that matter: on the upper boundary (not on the artificial low box)
    if len(V):
        V = V[(V > low[None, :] + 1e-9).all(axis=1)]
    order = np.lexsort(raw.T[::-1]) if len(raw) else np.arange(0)
    outer = _to_raw(work, V)
    oorder = np.lexsort(outer.T[::-1]) if len(outer) else np.arange(0)
    verr = np.array(approx.errors) if approx.errors else np.zeros((0, work.k))
    notes = tuple(notes) + tuple(n for n in approx.notes if n not in notes)
    return MultiResult(kind, value, lower, upper, raw[order], outer[oorder], float(err),
                       tuple(approx.choices[i] for i in order), scheduler, work,
                       approx.queries, accuracy, notes, tuple(approx.halfspaces),
                       precision, verr[order],
                       approx.full.work if isinstance(approx, _ProjApprox) else work)


def pareto_front(work: WorkModel, *, precision: float = 1e-4, max_queries: int = 2000,
                 batch: int = 3, progress=None) -> MultiResult:
    """Inner and outer approximation of the Pareto front at most ``precision`` apart.

    Each round queries the normals of up to ``batch`` inner facets, those farthest from the
    outer vertices still more than ``precision`` away (one backward pass for all of them on
    acyclic models).  With constraints among the objectives, the front of the ``=?``
    objectives over the schedulers that meet them (:func:`_constrained_front`)."""
    if any(o.bound is not None for o in work.objectives):
        return _constrained_front(work, precision=precision, max_queries=max_queries,
                                  batch=batch, progress=progress)
    ap = _Approx(work)
    ap.query_many(list(np.eye(work.k)))
    err, notes = _refine(ap, precision, max_queries, batch, progress)
    return _finish_result("pareto", ap, max(err, 0.0), notes=notes, precision=precision)


def _refine(ap, precision, max_queries, batch, progress):
    """Query facet normals until the outer vertices are within ``precision`` of the inner
    set; returns (distance, notes)."""
    err = 0.0
    notes: list[str] = []
    stalled, last_err = 0, np.inf
    while True:
        low, high = ap.box()
        V = ap.outer_vertices(low, high)
        err, ws = ap.directions(V, low, precision, batch)
        if progress is not None:
            progress(ap.queries, err)
        if err <= precision or not ws:
            break
        if ap.queries >= max_queries:
            notes.append(f"stopped after {max_queries} weight vectors with distance {err:.3g}")
            break
        if stalled >= 3:
            notes.append(f"refinement stalled at distance {err:.3g} (rounding): the outer "
                         f"approximation is still sound")
            break
        before = (len(ap.points), err)
        ap.query_many(ws)
        stalled = stalled + 1 if len(ap.points) == before[0] and err >= last_err else 0
        last_err = err
    return err, notes


def _select(work: WorkModel, keep) -> WorkModel:
    """The work model with only the objectives ``keep`` (same model and schedulers)."""
    from dataclasses import replace

    keep = list(keep)
    return replace(work, R=work.R[:, keep], offset=work.offset[keep], sign=work.sign[keep],
                   objectives=tuple(work.objectives[i] for i in keep), quotient=None)


def _constrained_front(work: WorkModel, *, precision, max_queries, batch, progress):
    """The Pareto front of the ``=?`` objectives over the schedulers meeting the
    constraints: the projection of (achievable set) ∩ (constraints).  Each weight vector
    ``u`` of the projected front is answered by a constrained optimisation ``max u . y``
    over the full-dimensional approximations (refined until its lower and upper bound are
    within a quarter of the precision): the lower bound's mixture of vertex schedulers is a
    vertex of the projected inner approximation (it meets the constraints), the upper bound
    an outer halfspace.  Strict constraints: feasibility is decided strictly
    (:func:`achievable`); the front is that of their closure."""
    cons = _strict_target(work)
    qidx = [i for i, o in enumerate(work.objectives) if o.bound is None]
    feas = achievable(_select(work, [i for i, _, _ in cons]), precision=precision,
                      max_queries=max_queries)
    proj = _ProjApprox(_select(work, qidx), work, qidx, cons, precision / 4, max_queries)
    if feas.value is False:
        return _finish_result("pareto", proj, 0.0, value="infeasible",
                              notes=(*feas.notes,
                                     "the constraints cannot be met by any scheduler"),
                              accuracy=feas.accuracy, precision=precision)
    proj.query_many(list(np.eye(len(qidx))))
    err, notes = _refine(proj, precision, max_queries, batch, progress)
    _drop_dominated(proj)
    notes = list(feas.notes) + notes
    if any(st for _, _, st in cons):
        notes.append("strict constraints: the front shown is that of their closure (its "
                     "boundary points meet them only with equality)")
    notes.append(f"front of the =? objectives over the schedulers meeting the constraints; "
                 f"each vertex is a mixture of {proj.full.queries} weight-vector schedulers' "
                 f"vertices")
    return _finish_result("pareto", proj, max(err, 0.0), notes=notes, precision=precision)


class _ProjApprox(_Approx):
    """The approximations of a constrained front, in the space of the ``=?`` objectives."""

    def __init__(self, qwork, work, qidx, cons, eps, max_queries):
        super().__init__(qwork)
        self.full = _Approx(work)
        self.full.query_many(list(np.eye(work.k)))
        self.qidx = np.asarray(qidx)
        self.c = np.full(work.k, -np.inf)
        for i, t, _ in cons:
            self.c[i] = t
        self.eps = eps
        self.max_queries = max_queries

    def query_many(self, ws):
        out = []
        full = self.full
        for w in ws:
            wf = _floor(w)
            U = np.zeros(full.work.k)
            U[self.qidx] = wf
            lam, up, stalled = None, None, 0
            while True:
                up, ystar = _outer_dir(full, self.c, U, self.qidx)
                if up is None:
                    break
                lam = _inner_dir(full, self.c, U, full.margin())
                lo = None if lam is None else float(lam @ np.array(full.points) @ U)
                if lo is not None and up - lo <= self.eps:
                    break
                if full.queries >= self.max_queries or stalled >= 2:
                    break
                low = np.minimum(np.array(full.points).min(axis=0),
                                 np.where(np.isfinite(self.c), self.c, np.inf)) - 1.0
                d, _, wdir = full.distance(ystar[None, :], low)
                if d <= full.tolerance(self.c):
                    break
                before = len(full.points)
                full.query(wdir)
                stalled = stalled + 1 if len(full.points) == before else 0
            self.queries += 1
            if up is None:
                continue
            scale = max(1.0, abs(up))
            self.halfspaces.append((wf, up + 1e-12 * scale * wf.sum()))
            if lam is None:
                continue
            y = (lam @ np.array(full.points))[self.qidx]
            out.append(y)
            if any(np.allclose(p, y, rtol=0, atol=1e-13 * scale) for p in self.points):
                continue
            self.points.append(y)
            self.raw.append(self.work.sign * y)
            self.choices.append(_mixture(full, lam))
            self.radius.append(0.0)
            self.errors.append(np.zeros(len(self.qidx)))
        for n in full.notes:
            if n not in self.notes:
                self.notes.append(n)
        return out


def _drop_dominated(ap: _Approx) -> None:
    """Remove the points another point dominates (early answers of a constrained front,
    found before the full approximation was refined near them)."""
    Y = np.array(ap.points)
    if len(Y) < 2:
        return
    tol = 1e-12 * max(1.0, float(np.abs(Y).max()))
    ge = np.all(Y[None, :, :] >= Y[:, None, :] - tol, axis=2)      # j weakly dominates i
    gt = np.any(Y[None, :, :] > Y[:, None, :] + tol, axis=2)
    dom = np.any(ge & gt, axis=1)
    keep = np.flatnonzero(~dom)
    for name in ("points", "raw", "choices", "radius", "errors"):
        lst = getattr(ap, name)
        setattr(ap, name, [lst[i] for i in keep])


def _inner_dir(ap: _Approx, c, U, margin):
    """lambda over the points maximising ``U . (sum lambda p)`` with ``sum lambda p >= c +
    margin`` on the constrained coordinates, or None."""
    from scipy.optimize import linprog

    Y = np.array(ap.points)
    m = Y.shape[0]
    fin = np.isfinite(c)
    res = linprog(-(Y @ U), A_ub=-Y.T[fin], b_ub=-(c[fin] + margin), A_eq=np.ones((1, m)),
                  b_eq=[1.0], bounds=(0, None), method="highs")
    if res.status != 0:
        return None
    lam = np.maximum(res.x, 0)
    lam = lam / lam.sum()
    if (lam @ Y[:, fin] < c[fin] + margin).any():
        return None   # HiGHS' own feasibility tolerance: not a sound witness
    return lam


def _outer_dir(ap: _Approx, c, U, qidx):
    """max ``U . y`` over the outer approximation with ``y >= c`` on the constrained
    coordinates: (value, point) or (None, None)."""
    from scipy.optimize import linprog

    k = len(c)
    W = np.array([w for w, _ in ap.halfspaces])
    v = np.array([x for _, x in ap.halfspaces])
    Y = np.array(ap.points)
    fin = np.isfinite(c)
    bounds = [(float(c[i]), None) if fin[i] else (float(Y[:, i].min()) - 1.0, None)
              for i in range(k)]
    res = linprog(-U, A_ub=W, b_ub=v, bounds=bounds, method="highs")
    if res.status != 0:
        return None, None
    return float(-res.fun), res.x


def _strict_target(work):
    """The constraints in max space: (index, threshold, strict)."""
    out = []
    for i, o in enumerate(work.objectives):
        if o.bound is None:
            continue
        op, thr = o.bound
        s = 1.0 if op in (">=", ">") else -1.0
        if s != work.sign[i]:
            raise InvalidArgumentError("constraint direction must match the objective's sign",
                                       parameter="work")
        out.append((i, s * float(thr), op in (">", "<")))
    return out


def _exact_targets(work, cons):
    """The constraints with their thresholds as the rationals they stand for."""
    from .exact import exact_probability

    return [(i, int(work.sign[i]) * exact_probability(work.sign[i] * t), st)
            for i, t, st in cons]


def _tie(work, ap, cons, d, tol, what):
    """Decide constraints that lie within numerical error of the front exactly (rational
    occupation-measure LP), or raise UndecidedError when the work model is too large."""
    from ..errors import UndecidedError
    from .multi_exact import MULTI_EXACT_LIMIT, exact_achievable

    got = exact_achievable(work, _exact_targets(work, cons))
    if got is None:
        i, t, _strict = cons[0]
        names = ", ".join(str(work.objectives[j].name or j) for j, _, _ in cons)
        where = (f"lie within {max(d, 0.0):.3g} of the Pareto front, inside its numerical "
                 f"error {tol:.3g}" if d <= tol else
                 f"are still {d:.3g} from the Pareto front when the refinement stopped "
                 f"(stalled or out of weight vectors)")
        raise UndecidedError(
            f"{what} is undecided: the bounds ({names}) {where}, and the model "
            f"({work.mdp.n_states} work states) is too large for the exact rational check "
            f"(at most {MULTI_EXACT_LIMIT})", state=int(work.state_of[work.init]),
            value=float(work.sign[i] * t), threshold=float(work.sign[i] * t))
    return got


def achievable(work: WorkModel, *, precision: float = 1e-4, max_queries: int = 500
               ) -> MultiResult:
    """Whether all constraints can be met at once (every objective has a bound).

    ``true`` once a mixture of the vertices meets every bound with a margin beyond the
    vertices' numerical error (``>`` and ``>=`` alike), ``false`` once an outer halfspace
    cuts the bound point off by more than that error; a bound point within the error of
    the front (where ``>`` and ``>=`` differ) is decided in exact rational arithmetic
    (:mod:`mcadas.engine.multi_exact`), or raises UndecidedError on large models."""
    cons = _strict_target(work)
    k = work.k
    c = np.full(k, -np.inf)
    for i, t, _ in cons:
        c[i] = t
    ap = _Approx(work)
    notes: list[str] = []
    ap.query_many(list(np.eye(k)))
    stalled = 0
    while True:
        tol = ap.tolerance(c)
        lam = _inner_lp(ap, c, None, margin=ap.margin())
        if lam is not None:
            return _finish_result("achievability", ap, 0.0, value=True,
                                  scheduler=_mixture(ap, lam), notes=notes,
                                  precision=precision)
        fin = np.isfinite(c)
        cf = np.where(fin, c, 0.0)
        for w, v in ap.halfspaces:
            if float(w @ cf) > v + tol * float(w.sum()):
                return _finish_result("achievability", ap, 0.0, value=False, notes=notes,
                                      precision=precision)
        low = np.minimum(np.array(ap.points).min(axis=0), c) - 1.0
        d, _, wdir = ap.distance(c[None, :], low)
        if d <= tol or stalled >= 2 or ap.queries >= max_queries:
            got = _tie(work, ap, cons, d, tol, "the multi-objective bound")
            notes.append(f"the bounds lie within {max(d, 0.0):.3g} of the Pareto front "
                         f"(numerical error {tol:.3g}): decided in exact rational "
                         f"arithmetic" if d <= tol else
                         f"the refinement stopped {d:.3g} from the bounds: decided in exact "
                         f"rational arithmetic")
            sched = None
            if got:
                lam = _inner_lp(ap, c, None, margin=0.0)
                if lam is None:
                    lam = _inner_lp(ap, c, None, margin=-2 * tol)
                if lam is not None:
                    sched = _mixture(ap, lam)
                    notes.append(f"the returned scheduler meets the bounds up to {2 * tol:.3g}")
            return _finish_result("achievability", ap, 0.0, value=got, scheduler=sched,
                                  notes=notes, accuracy="exact", precision=precision)
        before = len(ap.points)
        ap.query(wdir)
        stalled = stalled + 1 if len(ap.points) == before else 0


def optimum(work: WorkModel, *, precision: float = 1e-4, max_queries: int = 500
            ) -> MultiResult:
    """Optimise the single ``=?`` objective subject to the others' constraints.

    Strict constraints (``P>p``, ``R<r``): the constraints' feasibility is decided with
    their strictness (exactly on ties, as in :func:`achievable`); the value is then the
    supremum, which a scheduler attains only up to the precision when a strict bound is
    active, and the returned scheduler meets the strict bounds strictly."""
    cons = _strict_target(work)
    k = work.k
    free = [i for i, o in enumerate(work.objectives) if o.bound is None]
    if len(free) != 1:
        raise InvalidArgumentError("a numerical query has exactly one =? objective",
                                   parameter="work")
    q = free[0]
    c = np.full(k, -np.inf)
    for i, t, _ in cons:
        c[i] = t
    ap = _Approx(work)
    ap.query_many(list(np.eye(k)))
    notes: list[str] = []
    res = None
    stalled = 0
    up = lo = None
    has_strict = any(st for _, _, st in cons)
    while True:
        tol = ap.tolerance(c)
        up, ystar = _outer_lp(ap, c, q, slack=tol)
        if up is None:
            return _finish_result("numerical", ap, 0.0, value="infeasible",
                                  notes=("the constraints cannot be met by any scheduler",),
                                  accuracy="exact", precision=precision)
        res = _inner_lp(ap, c, q, margin=ap.margin())
        lo = None if res is None else float(np.dot(res, np.array(ap.points)[:, q]))
        # with a strict bound half the precision is kept for mixing in a strictly feasible
        # scheduler (_strictly_inside loses at most the other half)
        if lo is not None and up - lo <= (precision / 2 if has_strict else precision):
            break
        if ap.queries >= max_queries:
            notes.append(f"stopped after {max_queries} weight vectors")
            break
        low = np.minimum(np.array(ap.points).min(axis=0), np.where(np.isfinite(c), c, np.inf)
                         ) - 1.0
        d, _, wdir = ap.distance(ystar[None, :], low)
        if d <= tol or stalled >= 2:
            break
        before = len(ap.points)
        ap.query(wdir)
        stalled = stalled + 1 if len(ap.points) == before else 0
    strict = [x for x in cons if x[2]]
    if res is None or strict:
        # feasibility of the constraints (q unconstrained) with their strictness
        feas = achievable(_drop_objective(work, q), precision=precision,
                          max_queries=max_queries)
        notes.extend(feas.notes)
        if feas.value is False:
            return _finish_result("numerical", ap, 0.0, value="infeasible",
                                  notes=(*notes,
                                         "the constraints cannot be met by any scheduler"),
                                  accuracy=feas.accuracy, precision=precision)
        if res is None:
            res = _inner_lp(ap, c, q, margin=0.0)
        if res is None:
            res = _inner_lp(ap, c, q, margin=-2 * tol)
            if res is not None:
                notes.append(f"the constraints hold at the front only within rounding: the "
                             f"scheduler meets them up to {2 * tol:.3g}")
        if res is None:
            return _finish_result("numerical", ap, up, value=None,
                                  notes=tuple(notes) + ("no achieving scheduler found",),
                                  accuracy="estimated", precision=precision)
        lo = float(np.dot(res, np.array(ap.points)[:, q]))
    # the loop set up; lo is set by the loop (res found) or by the feasibility branch
    assert up is not None and lo is not None
    s = work.sign[q]
    sched = _mixture(ap, res)
    if strict and feas.scheduler is not None:
        sched, lo = _strictly_inside(ap, work, sched, res, feas, q, cons, precision, notes)
    value = s * lo
    lower, upper = (lo, up) if s > 0 else (-up, -lo)
    if up - lo > precision:
        notes.append(f"the bounds [lower, upper] are {up - lo:.3g} apart, above the precision "
                     f"{precision:g} (the refinement stopped); both are sound")
    return _finish_result("numerical", ap, up - lo, value=float(value), lower=float(lower),
                          upper=float(upper), scheduler=sched, notes=notes,
                          precision=precision)


def _drop_objective(work: WorkModel, q: int) -> WorkModel:
    """The work model without objective ``q`` (the constraints alone)."""
    keep = [i for i in range(work.k) if i != q]
    from dataclasses import replace

    return replace(work, R=work.R[:, keep], offset=work.offset[keep], sign=work.sign[keep],
                   objectives=tuple(work.objectives[i] for i in keep), quotient=None)


def _strictly_inside(ap, work, sched, lam, feas, q, cons, precision, notes):
    """Mix the optimal mixture with a scheduler meeting the strict bounds strictly, with
    a weight small enough to lose at most half the precision in objective q."""
    Y = np.array(ap.points)
    y = lam @ Y
    tol = ap.tolerance(np.array([t for _, t, _ in cons]))
    active = [i for i, t, st in cons if st and y[i] <= t + tol]
    if not active:
        return sched, float(y[q])
    inner = feas.scheduler
    yin = evaluate_objectives(work, inner) * work.sign
    loss = max(float(y[q] - yin[q]), 0.0)
    delta = 1.0 if loss <= 0 else min(1.0, 0.5 * precision / loss)
    comps = tuple(sched.components) + tuple(inner.components)
    wts = np.concatenate([(1 - delta) * sched.weights, delta * inner.weights])
    notes.append(f"a strict bound is active at the optimum: the value is a supremum; the "
                 f"scheduler mixes in a strictly feasible one with weight {delta:.3g}")
    return MixtureScheduler(wts, comps), float((1 - delta) * y[q] + delta * yin[q])


def _mixture(ap: _Approx, lam):
    keep = np.flatnonzero(lam > 1e-12)
    wts = lam[keep] / lam[keep].sum()
    return MixtureScheduler(wts, tuple(ap.choices[i] for i in keep))


def _hull_2d(Y, o):
    """Indices of the upper-right hull of 2-d points, by coordinate ``o`` descending (the
    other coordinate ascending)."""
    p = 1 - o
    order = np.lexsort((-Y[:, p], -Y[:, o]))
    front = []
    best = -np.inf
    for i in order:
        if Y[i, p] > best:
            front.append(int(i))
            best = Y[i, p]
    hull: list[int] = []
    for i in front:
        while len(hull) >= 2:
            a, b = Y[hull[-2]], Y[hull[-1]]
            cross = (b[o] - a[o]) * (Y[i, p] - a[p]) - (b[p] - a[p]) * (Y[i, o] - a[o])
            if cross <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    return hull


def _hull_max_2d(Y, o, a):
    """max of the other coordinate over the mixtures of the 2-d points ``Y`` whose
    coordinate ``o`` is at least ``a``: (value, weights) or None."""
    p = 1 - o
    H = _hull_2d(Y, o)
    lam = np.zeros(len(Y))
    if a > Y[H[0], o]:
        return None
    if a <= Y[H[-1], o]:
        lam[H[-1]] = 1.0
        return float(Y[H[-1], p]), lam
    for i, j in itertools.pairwise(H):
        if Y[i, o] >= a >= Y[j, o]:
            mu = (Y[i, o] - a) / (Y[i, o] - Y[j, o])
            lam[i], lam[j] = 1 - mu, mu
            return float((1 - mu) * Y[i, p] + mu * Y[j, p]), lam
    return None  # pragma: no cover - the hull covers [Y[H[-1], o], Y[H[0], o]]


def _inner_lp(ap: _Approx, c, q, margin=0.0):
    """lambda over the points with sum(lambda p) >= c + margin (and max of coordinate q),
    or None.  Two objectives: closed form on the hull (no LP, no scipy.optimize import)."""
    Y = np.array(ap.points)
    m, k = Y.shape
    fin = np.isfinite(c)
    ct = np.where(fin, c + margin, -np.inf)
    if k == 1:
        j = int(np.argmax(Y[:, 0]))
        if Y[j, 0] < ct[0]:
            return None
        lam = np.zeros(m)
        lam[j] = 1.0
        return lam
    if k == 2:
        if q is None:
            o = 0 if fin[0] else 1
            got = _hull_max_2d(Y, o, ct[o])
            if got is None or got[0] < ct[1 - o]:
                return None
            return got[1]
        o = 1 - q
        got = _hull_max_2d(Y, o, ct[o])
        return None if got is None else got[1]
    from scipy.optimize import linprog

    A_ub = -Y.T[fin]
    b_ub = -ct[fin]
    obj = np.zeros(m) if q is None else -Y[:, q]
    res = linprog(obj, A_ub=A_ub if fin.any() else None, b_ub=b_ub if fin.any() else None,
                  A_eq=np.ones((1, m)), b_eq=[1.0], bounds=(0, None), method="highs")
    if res.status != 0:
        return None
    lam = np.maximum(res.x, 0)
    lam = lam / lam.sum()
    if fin.any() and (lam @ Y[:, fin] < ct[fin]).any():
        return None   # HiGHS' own feasibility tolerance: not a sound witness
    return lam


def _outer_lp(ap: _Approx, c, q, slack=0.0):
    """max y_q over the outer approximation with y >= c - slack; (value, point) or
    (None, None) when that set is empty.  Two objectives: closed form."""
    k = len(c)
    W = np.array([w for w, _ in ap.halfspaces])
    v = np.array([x for _, x in ap.halfspaces])
    fin = np.isfinite(c)
    Y = np.array(ap.points)
    lowq = float(Y[:, q].min()) - 1.0
    if k == 2 and fin[1 - q]:
        o = 1 - q
        a = c[o] - slack
        val = float(np.min((v - W[:, o] * a) / W[:, q]))
        if val < lowq:
            return None, None
        y = np.empty(2)
        y[o], y[q] = a, val
        return val, y
    from scipy.optimize import linprog

    obj = -np.eye(k)[q]
    bounds = [(float(c[i] - slack) if fin[i] else None, None) for i in range(k)]
    # the point is unbounded below in unconstrained coordinates; bound them by the points
    for i in range(k):
        if not fin[i]:
            bounds[i] = (float(Y[:, i].min()) - 1.0, None)
    res = linprog(obj, A_ub=W, b_ub=v, bounds=bounds, method="highs")
    if res.status != 0:
        return None, None
    return float(res.x[q]), res.x


# ----------------------------------------------------------------------------- exact LP
def _lp_structure(work: WorkModel):
    """Occupation-measure LP data: flow matrix over states (rows: states, cols: rows +
    stop rows of neutral end components), objective rows (k x cols)."""
    mdp = work.mdp
    n, R = mdp.n_states, mdp.n_choices
    zero = ~(work.R != 0).any(axis=1)
    label, _ = graph.maximal_end_components(mdp, np.ones(n, bool), zero)
    stop_states = np.flatnonzero(label >= 0)
    P = mdp.transitions
    out = sp.csr_matrix((np.ones(R), (mdp.row_state, np.arange(R))), shape=(n, R))
    flow = out - P.T.tocsr()
    S = sp.csr_matrix((np.ones(stop_states.size), (stop_states, np.arange(stop_states.size))),
                      shape=(n, stop_states.size))
    A_eq = sp.hstack([flow, S]).tocsc()
    b = np.zeros(n)
    b[work.init] = 1.0
    Robj = np.hstack([work.R.T, np.zeros((work.k, stop_states.size))])
    return A_eq, b, Robj, stop_states


def _lp_solve(work, obj, A_ub=None, b_ub=None):
    from scipy.optimize import linprog

    A_eq, b, Robj, stops = _lp_structure(work)
    res = linprog(obj(Robj), A_ub=None if A_ub is None else A_ub(Robj),
                  b_ub=b_ub, A_eq=A_eq, b_eq=b, bounds=(0, None), method="highs")
    return res, Robj, stops


def _lp_scheduler(work, x, stops):
    mdp = work.mdp
    R = mdp.n_choices
    y = np.maximum(x[:R], 0)
    tot = np.add.reduceat(y, mdp.group_starts[:-1])
    rs = mdp.row_state
    probs = np.where(tot[rs] > 0, y / np.where(tot[rs] > 0, tot[rs], 1), 0.0)
    fill = np.flatnonzero(tot <= 0)
    probs[mdp.group_starts[fill]] = 1.0
    return RandomizedScheduler(probs)


def lp_weighted(work: WorkModel, w) -> float:
    """Exact ``max_sigma w . y`` (max space) by the occupation-measure LP."""
    ws = np.asarray(w, float) * work.sign
    res, _, _ = _lp_solve(work, lambda Ro: -(ws @ Ro))
    if res.status == 3:
        return np.inf
    if res.status != 0:
        raise NumericalError(f"LP failed: {res.message}")
    return float(-res.fun + ws @ work.offset)


def lp_point(work: WorkModel, w) -> np.ndarray:
    """The objective values (original units) of an LP-optimal scheduler for the weights
    ``w`` (max space)."""
    ws = np.asarray(w, float) * work.sign
    res, Robj, _ = _lp_solve(work, lambda Ro: -(ws @ Ro))
    if res.status != 0:
        raise NumericalError(f"LP failed: {res.message}")
    return Robj @ res.x + work.offset


def lp_achievable(work: WorkModel, thresholds) -> bool:
    """Exact: is there a scheduler with ``sign * x >= thresholds`` (max space; -inf for
    unconstrained objectives)?"""
    t = np.asarray(thresholds, float)
    fin = np.isfinite(t)
    S = work.sign
    res, _, _ = _lp_solve(work, lambda Ro: np.zeros(Ro.shape[1]),
                          A_ub=lambda Ro: -(S[:, None] * Ro)[fin],
                          b_ub=-(t - S * work.offset)[fin])
    return res.status == 0


def lp_optimum(work: WorkModel, q: int, thresholds):
    """Exact: max of objective q (max space) subject to the thresholds; returns
    ``(value in original units or "infeasible", randomised memoryless scheduler)``."""
    t = np.asarray(thresholds, float)
    fin = np.isfinite(t)
    S = work.sign
    res, _, stops = _lp_solve(work, lambda Ro: -S[q] * Ro[q],
                              A_ub=(lambda Ro: -(S[:, None] * Ro)[fin]) if fin.any() else None,
                              b_ub=-(t - S * work.offset)[fin] if fin.any() else None)
    if res.status == 2:
        return "infeasible", None
    if res.status != 0:
        raise NumericalError(f"LP failed: {res.message}")
    val = S[q] * (-res.fun) + work.offset[q]
    return float(val), _lp_scheduler(work, res.x, stops)

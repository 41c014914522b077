"""Robust numerics on interval models (:class:`~mcadas.models.IntervalDtmc` /
:class:`~mcadas.models.IntervalMdp`): formula-free entry points taking numpy masks.

Semantics (PRISM's): at every step the controller (scheduler) picks a row first, then nature
picks a distribution inside that row's intervals; nature's choice is memoryless.  Each of the
two optimises independently: ``ctrl`` and ``nature`` are ``"min"`` or ``"max"`` (on an interval
DTMC there is no controller).  ``Pmaxmin`` is ``ctrl="max", nature="min"``.

The inner optimisation over one row's polytope ``{p : lower <= p <= upper, sum p = 1}`` is the
classic greedy: give every successor its lower bound, then hand the remaining mass to the
successors in order of value (lowest first for a minimising nature) up to their upper bounds.
:class:`RobustBellman` does that for all rows at once: rows whose intervals are points go
through one sparse product; the others are grouped by their number of successors into one
dense block per group, where the mass placed before each successor comes from pairwise
comparisons (up to 8 successors) or a sort along the block (more), and the budget is spent
accordingly; there is no Python loop over rows or states.  Value iteration goes through
:meth:`RobustBellman.q_cached`, which keeps nature's resolution between iterates and solves
again only the rows whose resolution is no longer optimal; on the side a fixed resolution
bounds soundly (below for a maximising nature, above for a minimising one) the solver checks
that resolution only every few steps (``stale=True``).

Soundness: reachability values are least fixpoints, so iterating from 0 gives lower bounds at
every step, and every ``u`` with ``Phi(u) <= u`` (iterating from 1, or a verified guess as in
optimistic value iteration) is an upper bound, with or without end components.  For a
minimising nature the solver iterates only from 1 (stale resolutions) and verifies a guess
``l`` below with ``l <= Phi(l)``: sound because the fixpoint is unique once ``robust_prob0``
removed the states of value 0 (with a maximising controller, for its rows fixed; see
:func:`_certify_lower`).
"""

from __future__ import annotations

import itertools
from typing import Any, Literal, overload

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ..errors import ModelError, NotConvergedError, NumericalError, UnsupportedError
from ..models.interval import IntervalModel
from ..models.scheduler import Scheduler, StepScheduler
from .env import NumericResult, SolverEnv, resolve_env
from .graph import _entry_positions as _positions
from .graph import distinct, gather_rows, index_dtype, nnz_rows
from .result import Accuracy
from .system import _csr_matvec

__all__ = [
    "RobustBellman",
    "robust_bounded_until_probabilities",
    "robust_cumulative_rewards",
    "robust_next_probabilities",
    "robust_prob0",
    "robust_prob1",
    "robust_reachability_probabilities",
    "robust_reachability_rewards",
    "robust_row_rewards",
    "robust_until_probabilities",
    "worst_case_resolution",
]

UNIT_ROUNDOFF = np.finfo(float).eps / 2
#: bounds within this of 0 (after tightening) count as 0 in the graph precomputations
QUAL_TOL = 1e-12
_OPTS = ("min", "max")


# ----------------------------------------------------------------------------- helpers
def _check_opts(model, ctrl, nature):
    if not getattr(model, "is_interval", False):
        raise ModelError("robust computations need an interval model (IntervalDtmc or "
                         "IntervalMdp)")
    if nature not in _OPTS:
        raise UnsupportedError("an interval model query needs min or max over the "
                               "resolutions of the intervals (e.g. Pmin=? or Pmaxmin=?)")
    if model.is_mdp:
        if ctrl not in _OPTS:
            raise UnsupportedError("an interval MDP query needs both optimisations, scheduler "
                                   "first and nature second: Pmaxmin=?, Pmaxmax=?, Pminmin=? "
                                   "or Pminmax=?")
        return ctrl, nature
    return None, nature


def _mask(model, m, what):
    m = np.asarray(m)
    if m.dtype != np.bool_ or m.shape != (model.n_states,):
        raise ModelError(f"{what} must be a boolean mask of length {model.n_states}")
    return m


def _tight(model):
    """Tightened per-entry bounds with round-off near 0 snapped to 0."""
    lo, up = model.tight_bounds
    lo = np.where(lo < QUAL_TOL, 0.0, lo)
    up = np.where(up < QUAL_TOL, 0.0, up)
    return lo, up


class _RowStats:
    """Per-row sums of the (tight) bounds over entries into a state set, vectorised."""

    def __init__(self, model):
        self.model = model
        self.P = model.upper
        self.nr = nnz_rows(self.P)
        self.lo, self.up = _tight(model)
        self.R = self.P.shape[0]

    def sums(self, B):
        into = B[self.P.indices]
        lo_in = np.bincount(self.nr[into], weights=self.lo[into], minlength=self.R)
        up_in = np.bincount(self.nr[into], weights=self.up[into], minlength=self.R)
        lo_out = np.bincount(self.nr[~into], weights=self.lo[~into], minlength=self.R)
        up_out = np.bincount(self.nr[~into], weights=self.up[~into], minlength=self.R)
        return lo_in, up_in, lo_out, up_out

    def may_hit(self, B):
        """Some resolution puts positive mass into B."""
        into = B[self.P.indices] & (self.up > 0)
        return np.bincount(self.nr[into], minlength=self.R) > 0

    def can_avoid(self, B):
        """Some resolution puts no mass into B."""
        lo_in, _, _, up_out = self.sums(B)
        return (lo_in <= 0) & (up_out >= 1 - 1e-9)

    def must_hit(self, B):
        return ~self.can_avoid(B)


def _group_q(model, rows_ok, ctrl_max):
    """Per state: exists (ctrl reacher) / forall (ctrl avoider) over its rows."""
    gs = model.group_starts
    if not model.is_mdp:
        return rows_ok
    if ctrl_max:
        return np.logical_or.reduceat(rows_ok, gs[:-1])
    return np.logical_and.reduceat(rows_ok, gs[:-1])


def robust_prob0(model, phi, psi, *, ctrl_reach: bool, nature_reach: bool) -> np.ndarray:
    """States where the reach probability of ``phi U psi`` is 0 when the controller and
    nature each maximise (``*_reach=True``) or minimise it (a least fixpoint of
    "some/every row puts positive mass, for some/every resolution, into Z")."""
    st = _RowStats(model)
    att = _Attractor(model, st, psi, "may" if nature_reach else "must")
    return ~att.run(phi & ~psi, np.ones(st.R, bool), ctrl_reach)


def robust_prob1(model, phi, psi, *, ctrl_reach: bool, nature_reach: bool,
                 no: np.ndarray | None = None) -> np.ndarray:
    """States where the reach probability of ``phi U psi`` is 1 (nested fixpoint
    nu U. mu Z. psi | (phi & Q rows: the resolution stays in U and reaches Z)).

    Each round of the outer fixpoint is one backward attractor (:func:`_attractor`); the
    qualitative tests read the support of the upper bounds and the lower bounds' sums, so
    an edge with a zero lower bound is one nature may drop."""
    st = _RowStats(model)
    undecided = phi & ~psi
    if no is None:
        no = robust_prob0(model, phi, psi, ctrl_reach=ctrl_reach, nature_reach=nature_reach)
    U = ~no
    # every round starts from the same psi & U (each U is an attractor of it)
    att = _Attractor(model, st, psi & U, "room" if nature_reach else "must")
    while True:
        if nature_reach:
            # stay in U: some resolution has no mass outside U (lower bounds 0 there, upper
            # bounds into U summing to 1)
            into = U[st.P.indices]
            lo_U = np.bincount(st.nr[into], weights=st.lo[into], minlength=st.R)
            up_U = np.bincount(st.nr[into], weights=st.up[into], minlength=st.R)
            forced_out = np.bincount(st.nr[~into & (st.lo > 0)], minlength=st.R) > 0
            stay = ~forced_out & (up_U >= 1 - 1e-9)
            Z = att.run(undecided & U, stay, ctrl_reach, lo_U)
        else:
            stay = ~st.may_hit(~U)
            Z = att.run(undecided & U, stay, ctrl_reach)
        if (Z == U).all():
            return U
        U = Z


def _by_column(model):
    """The stored entries ordered by successor state: ``(order, ptr)``, the entry ids into
    state s being ``order[ptr[s]:ptr[s + 1]]`` (cached on the model)."""
    d = model.__dict__
    if "_robust_by_col" not in d:
        ind = model.upper.indices
        order = np.argsort(ind, kind="stable").astype(index_dtype(ind.size))
        ptr = np.zeros(model.n_states + 1, np.int64)
        np.cumsum(np.bincount(ind, minlength=model.n_states), out=ptr[1:])
        object.__setattr__(model, "_robust_by_col", (order, ptr))
    return d["_robust_by_col"]


class _Attractor:
    """Least fixpoints ``Z = Z0 | (cand & Q rows: row_ok & progress(Z))``, with ``Q`` "some
    row" (``ctrl_reach``) or "every row" of the state, and a row's progress into Z
    (``mode``): ``"may"`` some resolution puts positive mass into Z; ``"room"`` the same
    while the lower bounds into ``U \\ Z`` leave room (``lo_U``: per row, the lower bounds
    into U, a superset of Z); ``"must"`` every resolution puts positive mass into Z.

    The bounds' sums over the entries into Z0 are computed once (one pass over the
    entries, shared by every :meth:`run`); each run then goes backwards layer by layer: a
    new layer of Z adds the bounds of the entries into it to per-row sums (the rows' tests
    are monotone in Z) and decrements per-state counters of the rows still missing.  A run
    costs the entries into its layers, not one pass over the matrix per layer."""

    def __init__(self, model, st, Z0, mode):
        self.model, self.st, self.Z0, self.mode = model, st, Z0, mode
        into = Z0[st.P.indices]
        self.lo0 = np.bincount(st.nr[into], weights=st.lo[into], minlength=st.R)
        self.up0 = np.bincount(st.nr[into], weights=st.up[into], minlength=st.R)
        self.up_tot = np.bincount(st.nr, weights=st.up, minlength=st.R) \
            if mode == "must" else None
        self.order, self.ptr = _by_column(model)

    def run(self, cand, row_ok, ctrl_reach, lo_U=None):
        model, st, mode = self.model, self.st, self.mode
        rs = model.row_state
        n = model.n_states
        Z = self.Z0.copy()
        acc_lo, acc_up, up_tot = self.lo0.copy(), self.up0.copy(), self.up_tot

        def progress(rows):
            if mode == "may":
                return acc_up[rows] > 0
            if mode == "room":
                return (acc_up[rows] > 0) & (lo_U[rows] - acc_lo[rows] < 1 - 1e-9)
            return (acc_lo[rows] > 0) | (up_tot[rows] - acc_up[rows] < 1 - 1e-9)

        live = row_ok & cand[rs]          # rows that may still become progressive
        r = np.flatnonzero(live)
        r = r[progress(r)]
        live[r] = False
        if ctrl_reach:
            cnt = np.ones(n, np.int64)
        else:
            cnt = np.diff(model.group_starts).astype(np.int64)
        cnt -= np.bincount(rs[r], minlength=n)
        new = np.flatnonzero(cand & ~Z & (cnt <= 0))
        slot_r = np.empty(st.R, np.int64)
        slot_s = np.empty(n, np.int64)
        while new.size:
            Z[new] = True
            starts = self.ptr[new]
            lengths = self.ptr[new + 1] - starts
            total = int(lengths.sum())
            if not total:
                break
            ent = self.order[_positions(st.P, starts, lengths, total)]
            r = st.nr[ent]
            np.add.at(acc_up, r, st.up[ent])
            np.add.at(acc_lo, r, st.lo[ent])
            r = r[live[r]]
            r = distinct(r[progress(r)], slot_r)
            if not r.size:
                break
            live[r] = False
            s = rs[r]
            np.subtract.at(cnt, s, 1)
            new = distinct(s[(cnt[s] <= 0) & ~Z[s]], slot_s)
        return Z


# ----------------------------------------------------------------------------- operator
class RobustBellman:
    """One robust Bellman step on the rows of a set of states.

    ``q(x)[r] = b[r] + opt_nature over p in the polytope of row r of sum_j p_j x[j]`` for the
    selected rows (``rows``, sorted), reduced per state by the controller's min/max.  ``x`` is
    a full-length state vector; the entries of rows may point anywhere.
    """

    def __init__(self, model: IntervalModel, rows: np.ndarray, nature: str,
                 ctrl: str | None = None,
                 b: np.ndarray | None = None, entry_mask: np.ndarray | None = None,
                 columns: tuple[np.ndarray, int] | None = None):
        """``columns`` = (``col_of``, ``n_cols``): evaluate on vectors of length ``n_cols``
        whose entry ``col_of[s]`` holds the value of state s (several states may share a
        column, e.g. the known states of one value); :attr:`states` are then columns."""
        self.model = model
        self.nature = nature
        self.ctrl = ctrl
        rows = np.asarray(rows, np.int64)
        self.rows = rows
        lo_all, up_all = model.tight_bounds
        if entry_mask is not None:
            lo_all, up_all = _restrict(model, entry_mask)
        P = model.upper
        ind, lo, own = gather_rows(sp.csr_matrix((lo_all, P.indices, P.indptr),
                                                 shape=P.shape), rows)
        n_cols = P.shape[1]
        if columns is not None:
            col_of, n_cols = columns
            ind = col_of[ind].astype(ind.dtype, copy=False)
        up = up_all[_entry_positions(P, rows)] if rows.size else np.zeros(0)
        n_rows = rows.size
        self.n_rows = n_rows
        self.b = np.zeros(n_rows) if b is None else np.asarray(b, float)
        self._b_any = bool(self.b.any())
        width = np.maximum(up - lo, 0.0)
        deg = np.bincount(own, minlength=n_rows)
        slo = np.bincount(own, weights=lo, minlength=n_rows)
        self.budget = np.clip(1.0 - slo, 0.0, 1.0)
        wide = np.bincount(own, weights=(width > 0).astype(float), minlength=n_rows) > 0
        wide &= self.budget > 0
        self.L = sp.csr_matrix((lo, ind, np.concatenate([[0], np.cumsum(deg)])),
                               shape=(n_rows, n_cols))
        self._entry_row = own
        # interval rows grouped by degree: dense (d x k) blocks, with work buffers
        self.groups = []
        self._work = []
        wide_rows = np.flatnonzero(wide)
        starts = np.concatenate([[0], np.cumsum(deg)])
        for d in np.unique(deg[wide_rows]):
            rr = wide_rows[deg[wide_rows] == d]
            pos = starts[rr][None, :] + np.arange(d)[:, None]      # d x k, contiguous rows
            # intp columns: numpy gathers with int32 indices convert them first (2-3x)
            self.groups.append((rr, np.ascontiguousarray(ind[pos], dtype=np.intp),
                                np.ascontiguousarray(width[pos]), self.budget[rr]))
            self._work.append((np.empty((d, rr.size)), np.empty((d, rr.size)),
                               np.empty(rr.size, bool), np.empty(rr.size), np.empty(rr.size)))
        self.n_interval_rows = int(wide_rows.size)
        # row -> state reduction (rows are sorted by state)
        rs = model.row_state[rows]
        if columns is not None:
            rs = columns[0][rs]
        first = np.concatenate([[True], rs[1:] != rs[:-1]]) if rs.size else np.zeros(0, bool)
        self.starts = np.flatnonzero(first)
        self.states = rs[self.starts]
        self.row_owner = np.cumsum(first) - 1 if rs.size else np.zeros(0, np.int64)
        self._row_states = rs

    # ---------------------------------------------------------------- evaluation
    @overload
    def q(self, x: np.ndarray, *, want_p: Literal[False] = False, a: int = 0,
          b: int | None = None) -> np.ndarray: ...

    @overload
    def q(self, x: np.ndarray, *, want_p: Literal[True], a: int = 0,
          b: int | None = None) -> tuple[np.ndarray, list[np.ndarray]]: ...

    def q(self, x: np.ndarray, *, want_p: bool = False, a: int = 0, b: int | None = None
          ) -> np.ndarray | tuple[np.ndarray, list[np.ndarray]]:
        """Row values of rows ``a:b`` (all by default); with ``want_p`` also nature's extra
        mass per (group, entry) (full evaluation only)."""
        b = self.n_rows if b is None else b
        L = self.L
        e0, e1 = int(L.indptr[a]), int(L.indptr[b])
        if a == 0 and b == self.n_rows:
            out = L @ x + self.b
        else:
            out = np.bincount(self._entry_row[e0:e1] - a,
                              weights=L.data[e0:e1] * x[L.indices[e0:e1]],
                              minlength=b - a) + self.b[a:b]
        extras = []
        desc = self.nature == "max"
        for (rr, cols, W, budget), (Vb, Bb, cb, tb, sb) in zip(self.groups, self._work):
            if a or b != self.n_rows:
                g0, g1 = np.searchsorted(rr, [a, b])
                if g0 == g1:
                    continue
            else:
                g0, g1 = 0, rr.size
            sl = slice(g0, g1)
            V = Vb[:, sl]
            np.take(x, cols[:, sl], out=V)
            A = _greedy(V, W[:, sl], budget[sl], desc, (Bb[:, sl], cb[sl], tb[sl]))
            if want_p:
                A = A.copy()
            acc = sb[sl]
            np.multiply(A[0], V[0], out=acc)
            for i in range(1, V.shape[0]):
                np.multiply(A[i], V[i], out=tb[sl])
                acc += tb[sl]
            if g0 == 0 and g1 == rr.size and rr.size == out.size:
                out += acc                      # every row is an interval row, in order
            else:
                out[rr[sl] - a] += acc
            if want_p:
                extras.append(A)
        return (out, extras) if want_p else out

    def reduce(self, q: np.ndarray) -> np.ndarray:
        if q.size == 0:
            return q
        if self.starts.size == q.size:         # one row per state
            return q
        if self.ctrl is None:
            return q[self.starts]
        cols: Any = self.__dict__.get("_choice_cols")
        if cols is None:
            # choice by choice: the first row of every state, then the j-th row of the
            # states that have one (a gather per choice index; reduceat for many choices)
            cnt = np.diff(np.append(self.starts, self.n_rows))
            cols = []
            for j in range(1, int(cnt.max(initial=1))):
                if j > 8:
                    cols = False
                    break
                s = np.flatnonzero(cnt > j)
                cols.append((s, self.starts[s] + j))
            self._choice_cols = cols
        f = np.maximum if self.ctrl == "max" else np.minimum
        if not cols:
            return f.reduceat(q, self.starts)
        r = q[self.starts]
        for s, rr in cols:
            r[s] = f(r[s], q[rr])
        return r

    def __call__(self, x: np.ndarray, slot: str | None = None, stale: bool = False
                 ) -> np.ndarray:
        """One robust step reduced per state; with ``slot``, through the cached resolution
        of that slot (:meth:`q_cached`), for a sequence of iterates; ``stale`` as there."""
        return self.reduce(self.q(x) if slot is None else self.q_cached(x, slot, stale))

    # ---------------------------------------------------------------- cached resolution
    def q_cached(self, x: np.ndarray, slot: str = "x", stale: bool = False) -> np.ndarray:
        """Row values as :meth:`q`, computed through nature's resolution of the previous
        call with the same ``slot`` (a point matrix, one sparse product) after checking
        that it is still optimal for ``x``.

        The greedy's resolution is optimal for ``x`` as long as no successor that could take
        more mass is worth more (less, for a minimising nature) than one that could give
        some away.  In a greedy resolution one successor per row, the *pivot*, is the last
        to receive mass: the successors before it are full, those after it get nothing.
        So d - 1 comparisons per row (full successors against the pivot, the pivot against
        the empty ones) prove the resolution optimal; successors of zero width take no
        part.  Each slot keeps a point matrix of its resolution and a sparse matrix of
        these differences, one check row per comparison.  One product with it finds the
        rows whose resolution broke (ties are fine); only those are solved again (pairwise
        comparisons for up to 8 successors, no sort) and rewritten.

        Most steps do not even need that product: the slot remembers every check's margin
        at the last full check and how far ``x`` has moved since (the sum of the largest
        changes per call).  A check whose margin was at least twice that distance still
        holds, so only the checks whose margin was below a threshold (and those of rows
        solved again since) are evaluated, a few gathers, until ``x`` has moved by half
        the threshold; then the next call makes a full check and sets a new threshold.
        Values converge, so the distance grows ever more slowly and most steps cost one
        sparse product and a pass over ``x``.

        With ``stale`` the resolution is checked (and repaired) only every few calls; the
        calls in between are one sparse product through the slot's resolution as it is,
        a distribution inside every row's intervals but not necessarily nature's best for
        ``x`` (their result is a buffer of the slot, overwritten by its next such call).
        Such a step is a robust step for a *fixed* nature, so for a maximising
        nature it is at most the robust one (at least, for a minimising nature): iterates
        bounding the value from below (from above) stay sound, as in modified policy
        iteration; the caller needs exact steps for the other side and the final
        certification.  The number of calls between checks adapts: it doubles (up to
        :data:`_STALE_MAX`) while the checks find that repairing the resolution changes
        the row values by at most :data:`_STALE_LOSS` times the step's own change, and
        halves when they change by more than :data:`_STALE_BAD` times; there are at least
        :data:`_STALE_MIN` calls between checks (:data:`_STALE_MIN_LAZY` while the slot
        is in its lazy phase, where a check is a fresh greedy step) (see
        :meth:`stale_fresh`).  These checks are full checks (no margins: the iterate moves
        by many steps between two of them), and a new slot starts in the lazy phase (its
        checks are built when few rows change)."""
        slots = self.__dict__.setdefault("_slots", {})
        st = slots.get(slot)
        if st is None:
            st = slots[slot] = self._new_slot(x, lazy=stale)
            st["fresh"] = True
            if stale and st["lazy"]:
                # (the resolution is the greedy for x; its checks come when few rows change)
                out = st["P"] @ x
                if self._b_any:
                    out += self.b
                return out
            return self._values(st, x)
        if not stale or not st["n_checks"]:
            return self._values(st, x)
        if st["since"] < st["every"]:
            st["since"] += 1
            st["fresh"] = False
            P = st["P"]
            out = st.get("out")
            if out is None or _csr_matvec is None or np.may_share_memory(out, x):
                out = st["out"] = np.empty(P.shape[0])
            # (into the slot's buffer: the caller uses a stale step before the next one)
            if self._b_any:
                np.copyto(out, self.b)
            else:
                out.fill(0.0)
            if _csr_matvec is not None:
                _csr_matvec(P.shape[0], P.shape[1], P.indptr, P.indices, P.data, x, out)
            else:            # pragma: no cover - without scipy's private kernel
                out += P @ x
            return out
        st["since"] = 0
        st["loss"] = 0.0
        out = self._values(st, x, measure=True, epochs=False)
        loss = st["loss"]
        prog = float(np.abs(out - x[self._row_states]).max()) if out.size else 0.0
        st["fresh"] = loss <= _STALE_LOSS * prog
        if loss <= _STALE_LOSS * prog:
            st["every"] = min(2 * st["every"] + 1, _STALE_MAX)
        elif loss > _STALE_BAD * prog:
            st["every"] //= 2
        st["every"] = max(st["every"], _STALE_MIN_LAZY if st["lazy"] else _STALE_MIN)
        return out

    def stale_fresh(self, slot: str) -> bool:
        """Whether the last ``stale`` call of ``slot`` checked the resolution and found it
        optimal (its result was a robust step); if not, the next call checks."""
        st = self.__dict__.get("_slots", {}).get(slot)
        if st is None:
            return False
        if not st.get("fresh", False):
            st["since"] = st["every"]
            return False
        return True

    def seed_slot(self, slot: str, src: str) -> None:
        """Start ``slot`` from a copy of the resolution (and its checks) of ``src``, e.g.
        the certification's exact steps from the resolution the lower iterate reached; the
        copy's first call makes a full check.  Nothing happens if ``src`` has no checked
        resolution (it is new, or in its lazy phase): ``slot`` then starts afresh."""
        slots = self.__dict__.setdefault("_slots", {})
        s0 = slots.get(src)
        if s0 is None or s0["lazy"] or not s0["n_checks"]:
            slots.pop(slot, None)
            return
        M = s0["M"].copy()
        nnz = self.L.nnz
        P = sp.csr_matrix((M.data[:nnz], M.indices[:nnz], s0["P"].indptr), shape=s0["P"].shape)
        D = sp.csr_matrix((M.data[nnz:], M.indices[nnz:], s0["D"].indptr), shape=s0["D"].shape)
        P.data, P.indices = M.data[:nnz], M.indices[:nnz]
        D.data, D.indices = M.data[nnz:], M.indices[nnz:]
        st = dict(s0)
        st.update(P=P, D=D, M=M, prev=s0["prev"].copy(), tmp=np.empty_like(s0["tmp"]),
                  track=False, moved=0.0, thresh=-1.0, epoch=0, backoff=0, wait=0,
                  near=np.zeros(0, np.int64), every=0, since=0, loss=0.0, fresh=False)
        slots[slot] = st

    def _new_slot(self, x, lazy=False):
        L = self.L
        starts = L.indptr
        groups = []
        base = 0
        for rr, cols, W, budget in self.groups:
            d, k = cols.shape
            pos = starts[rr][None, :] + np.arange(d)[:, None]
            s0 = int(starts[rr[0]])
            contig = bool((starts[rr] == s0 + d * np.arange(k)).all())
            g = {"rows": rr, "pos": pos, "W": W, "cols": cols, "lo": L.data[pos],
                 "budget": budget, "base": base, "k": k, "d": d,
                 "view": (s0, s0 + d * k) if contig else None}
            groups.append(g)
            base += (d - 1) * k
        # one matrix [P; D] (the resolution, then the checks) for one product when both
        # are needed, and two views of it
        nnz = L.nnz
        it = np.int32 if nnz + 2 * base < 2 ** 31 - 1 else np.int64
        data = np.concatenate([L.data, np.zeros(2 * base)])
        ind = np.concatenate([L.indices, np.zeros(2 * base, it)]).astype(it, copy=False)
        dptr = np.arange(0, 2 * base + 1, 2, dtype=it)
        M = sp.csr_matrix((data, ind, np.concatenate([L.indptr.astype(it), nnz + dptr[1:]])),
                          shape=(L.shape[0] + base, L.shape[1]))
        P = sp.csr_matrix((M.data[:nnz], M.indices[:nnz], L.indptr.astype(it)), shape=L.shape)
        D = sp.csr_matrix((M.data[nnz:], M.indices[nnz:], dptr), shape=(base, L.shape[1]))
        # views, set after construction (scipy copies a small view of a large array)
        P.data, P.indices = M.data[:nnz], M.indices[:nnz]
        D.data, D.indices = M.data[nnz:], M.indices[nnz:]
        st = {"P": P, "D": D, "M": M, "groups": groups, "n_checks": base, "lazy": False,
              "n_wide": sum(g["k"] for g in groups),
              "prev": np.array(x, float), "tmp": np.empty(len(x)), "track": True,
              "moved": 0.0, "thresh": -1.0, "epoch": 0, "backoff": 0, "wait": 0,
              "near": np.zeros(0, np.int64), "every": 0, "since": 0, "loss": 0.0,
              "fresh": False}
        if lazy and groups:
            for g in groups:
                self._regreedy(st, g, x)
            st["lazy"] = True
        else:
            for g in groups:
                self._resolve(st, g, x, None)
        return st

    def _resolve(self, st, g, x, idx):
        """Nature's greedy resolution of the group's rows ``idx`` (None: all) against ``x``,
        written into the slot's point matrix, with the rows' optimality checks."""
        P, D = st["P"], st["D"]
        d, k = g["d"], g["k"]
        if idx is None:
            sel: Any = slice(None)
            cols, W, lo, budget = g["cols"], g["W"], g["lo"], g["budget"]
            ridx = np.arange(k)
        else:
            sel = idx
            cols, W = g["cols"][:, idx], g["W"][:, idx]
            lo, budget = g["lo"][:, idx], g["budget"][idx]
            ridx = idx
        V = x[cols]
        desc = self.nature == "max"
        A, rank = _greedy_ranked(V, W, budget, desc)
        new = lo + A
        if idx is None and g["view"] is not None:
            a, b = g["view"]
            P.data[a:b] = new.T.ravel()
        else:
            P.data[g["pos"][:, sel]] = new
        # the pivot: the last successor (in preference order) that receives mass
        r_n = ridx.size
        # (the entries with A > 0 have keys >= 0: shift the others below every key)
        key = rank - 2.0 * (rank.max(initial=0.0) + 1.0) * (A <= 0)
        piv = np.argmax(key, axis=0) if d > 2 else (key[1] > key[0]).astype(np.intp)
        flat = np.arange(r_n)
        colp = cols.ravel()[piv * r_n + flat]
        s_full = 1.0 if desc else -1.0        # full successors: worth at least the pivot
        b0 = 2 * g["base"]
        Di = D.indices[b0:b0 + 2 * (d - 1) * k].reshape(d - 1, k, 2)
        Dd = D.data[b0:b0 + 2 * (d - 1) * k].reshape(d - 1, k, 2)
        Af, Wf, cf = A.ravel(), W.ravel(), cols.ravel()
        for i in range(d - 1):
            # check i compares the i-th successor other than the pivot with the pivot
            e = (i + (piv <= i)) * r_n + flat
            s = np.where(Af[e] > 0, s_full, -s_full)
            s *= Wf[e] > 0
            Di[i, sel, 0] = cf[e]
            Di[i, sel, 1] = colp
            Dd[i, sel, 0] = s
            Dd[i, sel, 1] = -s

    def _regreedy(self, st, g, x):
        """Nature's greedy resolution of all the group's rows against ``x`` written into the
        slot's point matrix (not the checks); returns how many rows changed."""
        P = st["P"]
        A, _ = _greedy_ranked(x[g["cols"]], g["W"], g["budget"], self.nature == "max")
        new = g["lo"] + A
        if g["view"] is not None:
            a, b = g["view"]
            old = P.data[a:b].reshape(g["k"], g["d"]).T
        else:
            old = P.data[g["pos"]]
        changed = int(np.count_nonzero((new != old).any(axis=0)))
        if g["view"] is not None:
            old[...] = new
        else:
            P.data[g["pos"]] = new
        return changed

    def _values(self, st, x, measure=False, epochs=True):
        """Row values through the slot's resolution, after solving again the rows whose
        resolution is no longer optimal for ``x`` (see :meth:`q_cached`); without
        ``epochs`` every call makes the full check (the checks of stale steps, many steps
        apart: the margins would not outlast them)."""
        P, D = st["P"], st["D"]
        nchk = st["n_checks"]
        if not nchk:
            out = P @ x
            if self._b_any:
                out += self.b
            return out
        if st["lazy"]:
            # many resolutions are changing: a fresh greedy for every row, no checks, until
            # few rows change from one step to the next
            old_out = P @ x if measure else None
            changed = sum(self._regreedy(st, g, x) for g in st["groups"])
            out = P @ x
            if old_out is not None and changed:
                st["loss"] = float(np.abs(out - old_out).max())
            if changed <= st["n_wide"] * _LAZY_EXIT:
                st["lazy"] = False
                for g in st["groups"]:
                    self._resolve(st, g, x, None)     # the pivots and checks
                st["thresh"], st["near"] = -1.0, np.zeros(0, np.int64)
            if self._b_any:
                out += self.b
            return out
        near = st["near"]
        step = -1.0
        if st["track"] and epochs:
            tmp = st["tmp"]
            np.subtract(x, st["prev"], out=tmp)
            step = max(float(tmp.max()), -float(tmp.min())) if tmp.size else 0.0
            np.copyto(st["prev"], x)
        moved = st["moved"] + step
        # a check's margin shrinks by at most 2 * moved (margins are exact in sign)
        if st["thresh"] >= 0 and step >= 0 and \
                2.0 * moved * (1 + 1e-12) <= st["thresh"] * (1 - 1e-12):
            st["moved"] = moved
            st["epoch"] += 1
            out = P @ x
            i0 = 2 * near
            gap = D.data[i0] * x[D.indices[i0]] + D.data[i0 + 1] * x[D.indices[i0 + 1]]
            bad = near[gap < 0]
        else:
            both = st["M"] @ x
            out, gap = both[:P.shape[0]], both[P.shape[0]:]
            bad = np.flatnonzero(gap < 0)
            if epochs:
                self._new_epoch(st, gap, step, x)
        if bad.size:
            added = []
            full = False
            for g in st["groups"]:
                k, lo_r = g["k"], g["base"]
                hi_r = lo_r + (g["d"] - 1) * k
                sel = bad[(bad >= lo_r) & (bad < hi_r)]
                if not sel.size:
                    continue
                idx = np.unique((sel - lo_r) % k)
                if idx.size > k * _LAZY_ENTER:   # many: fresh greedy steps for a while
                    full = True
                    break
                else:
                    self._resolve(st, g, x, idx)
                    pos = g["pos"][:, idx]
                    new_v = (P.data[pos] * x[P.indices[pos]]).sum(axis=0)
                    if measure:
                        st["loss"] = max(st["loss"], float(
                            np.abs(new_v - out[g["rows"][idx]]).max(initial=0.0)))
                    out[g["rows"][idx]] = new_v
                    added.append((lo_r + np.arange(g["d"] - 1)[:, None] * k
                                  + idx[None, :]).ravel())
            if full:
                st["lazy"] = True
                old_out = out.copy() if measure else None
                for g in st["groups"]:
                    self._regreedy(st, g, x)
                out = P @ x
                if old_out is not None:
                    st["loss"] = max(st["loss"], float(np.abs(out - old_out).max()))
                st["thresh"] = -1.0
                st["near"] = np.zeros(0, np.int64)
            elif st["thresh"] >= 0:
                # the checks of rows solved again have unknown margins: watch them too
                # (``near_mask`` marks the watched checks of this epoch)
                mask = st["near_mask"]
                a = np.concatenate(added)
                a = a[~mask[a]]
                mask[a] = True
                st["near"] = np.concatenate([st["near"], a])
        if self._b_any:
            out += self.b
        return out

    def _new_epoch(self, st, gap, step, x):
        """After a full check: the threshold and the checks to watch until ``x`` has moved
        by half of it, or none for a while when the last such epoch lasted at most one step
        (iterates that move by more than their margins each step)."""
        if st["thresh"] >= 0:
            st["backoff"] = 0 if st["epoch"] > 1 else min(2 * st["backoff"] + 1, 32)
            st["wait"] = st["backoff"]
        st["thresh"], st["moved"], st["epoch"] = -1.0, 0.0, 0
        st["near"] = np.zeros(0, np.int64)
        if st["wait"] > 0:
            st["wait"] -= 1
            st["track"] = st["wait"] == 0          # measure the step before the next epoch
            if st["track"]:
                np.copyto(st["prev"], x)
            return
        if not st["track"]:
            st["track"] = True
            np.copyto(st["prev"], x)
        if step < 0:
            return                                  # no step measured yet: next time
        nchk = st["n_checks"]
        thresh = 16.0 * step                        # room for about 8 more steps this size
        D = st["D"]
        near = np.flatnonzero((gap < thresh) & (D.data[0::2] != 0))
        for _ in range(6):                          # too many: a shorter epoch
            if near.size <= nchk // _NEAR_FRACTION:
                break
            thresh /= 8
            near = near[gap[near] < thresh]
        else:
            if near.size > nchk // _NEAR_FRACTION:
                thresh = 0.0
                near = near[gap[near] < 0]
        st["thresh"], st["near"] = thresh, near
        mask = np.zeros(nchk, bool)
        mask[near] = True
        st["near_mask"] = mask


    def argopt(self, q: np.ndarray, v: np.ndarray | None = None, tol: float = 0.0
               ) -> np.ndarray:
        """Global row of the first optimal row per state (controller's choice)."""
        if v is None:
            v = self.reduce(q)
        vr = v[self.row_owner]
        good = (q >= vr - tol) if self.ctrl != "min" else (q <= vr + tol)
        R = q.size
        idx = np.where(good, np.arange(R), R)
        first = np.minimum.reduceat(idx, self.starts)
        return self.rows[first]

    def resolution(self, x: np.ndarray) -> sp.csr_matrix:
        """Nature's optimal distributions (one per selected row) against values ``x``."""
        _, extras = self.q(x, want_p=True)
        data = self.L.data.copy()
        indptr = self.L.indptr
        for (rr, cols, W, budget), A in zip(self.groups, extras):
            pos = indptr[rr][None, :] + np.arange(cols.shape[0])[:, None]
            data[pos] += A
        return sp.csr_matrix((data, self.L.indices.copy(), indptr.copy()), shape=self.L.shape)


#: a slot turns to fresh greedy steps when more than this fraction of a group's rows must be
#: solved again, and back to checks when at most this fraction changed in a step
_LAZY_ENTER = 0.1
_LAZY_EXIT = 0.05

#: the checks watched between full checks are at most this fraction of all checks
_NEAR_FRACTION = 4

#: ``stale`` cached steps (:meth:`RobustBellman.q_cached`): at most this many calls through
#: an unchecked resolution between two checks; the gap grows while repairing the resolution
#: changes row values by at most this multiple of the step's own change (a check costs a
#: few steps: a smaller gain does not pay for checking more often), and halves when they
#: change by more than ``_STALE_BAD`` times; at least ``_STALE_MIN`` calls between checks
#: (``_STALE_MIN_LAZY`` in the lazy phase, where a check is a fresh greedy step)
_STALE_MAX = 31
_STALE_LOSS = 1.0
_STALE_BAD = 4.0
_STALE_MIN = 1
_STALE_MIN_LAZY = 3

#: whether :func:`_solve` iterates one side through stale resolutions (benchmarks compare)
_AMORTISE = True

#: rows with at most this many successors use pairwise comparisons instead of a sort
_PAIRWISE_MAX = 8


def _greedy(V, W, budget, desc, work=None):
    """Nature's extra mass per entry of a (d x k) block (entry position x row): lower bounds
    are already given; the remaining ``budget`` goes to the entries in order of value
    (highest first when ``desc``), each up to its width ``W``; ties go to the lower position.

    For small d the mass placed *before* each entry is a sum over the d(d-1)/2 pairwise
    comparisons (contiguous column operations, no sort); larger blocks sort.  ``work`` =
    (d x k float, k bool, k float) buffers avoid fresh allocations (page faults dominate
    otherwise); the result is written into the first one."""
    d, k = V.shape
    if work is None:
        work = (np.empty((d, k)), np.empty(k, bool), np.empty(k))
    if d == 2:
        # closed form: the preferred successor takes min(budget, its width), the other
        # takes what is left up to its width
        A, c, tmp = work
        (np.greater_equal if desc else np.less_equal)(V[0], V[1], out=c)
        np.minimum(budget, W[0], out=A[0])          # entry 0 first
        np.subtract(budget, W[1], out=tmp)          # entry 1 first: 0 gets the rest
        np.clip(tmp, 0.0, W[0], out=tmp)
        np.copyto(A[0], tmp, where=~c)
        np.subtract(budget, A[0], out=A[1])
        np.clip(A[1], 0.0, W[1], out=A[1])
        return A
    if d <= _PAIRWISE_MAX:
        before, c, tmp = work
        _served_before(V, W, desc, before, c, tmp)
        np.subtract(budget, before, out=before)
        np.minimum(before, W, out=before)
        return np.maximum(before, 0.0, out=before)
    order = np.argsort(-V if desc else V, axis=0, kind="stable")
    Ws = np.take_along_axis(W, order, axis=0)
    prev = np.cumsum(Ws, axis=0) - Ws
    As = np.clip(np.minimum(budget[None, :] - prev, Ws), 0.0, None)
    A = np.empty_like(As)
    np.put_along_axis(A, order, As, axis=0)
    return A


def _served_before(V, W, desc, before, c, tmp):
    """``before[j]``: the total width of the entries that a (d x k) block serves before
    entry j (pairwise comparisons of the columns; on ties the lower index goes first).
    Written into ``before``; ``c`` (k bool) and ``tmp`` (k float) are scratch."""
    d = V.shape[0]
    before[...] = 0.0
    cmp = np.greater_equal if desc else np.less_equal
    for i in range(d):
        for j in range(i + 1, d):
            cmp(V[i], V[j], out=c)                  # i goes first (ties too)
            np.multiply(W[i], c, out=tmp)
            before[j] += tmp
            np.logical_not(c, out=c)
            np.multiply(W[j], c, out=tmp)
            before[i] += tmp


def _greedy_ranked(V, W, budget, desc):
    """:func:`_greedy` on a (d x k) block together with a key per entry that grows along
    the order of preference among the entries that receive mass: ``(A, key)``, both d x k,
    in the entries' positions (the pivot, the last entry to receive mass, has the largest
    key among those with ``A > 0``)."""
    d, k = V.shape
    if d <= _PAIRWISE_MAX:
        # before[j]: the width of the entries served before j (their A > 0 entries then
        # have strictly growing ``before``, since every such entry has a positive width)
        # (plain products with the comparison: masked ufuncs (where=) are 5x slower)
        before = np.empty((d, k))
        _served_before(V, W, desc, before, np.empty(k, bool), np.empty(k))
        A = np.subtract(budget, before)
        np.minimum(A, W, out=A)
        return np.maximum(A, 0.0, out=A), before
    order = np.argsort(-V if desc else V, axis=0, kind="stable")
    Ws = np.take_along_axis(W, order, axis=0)
    prev = np.cumsum(Ws, axis=0) - Ws
    As = np.clip(np.minimum(budget[None, :] - prev, Ws), 0.0, None)
    A = np.empty_like(As)
    np.put_along_axis(A, order, As, axis=0)
    rank = np.empty((d, k))
    np.put_along_axis(rank, order, np.broadcast_to(np.arange(d, dtype=float)[:, None],
                                                   (d, k)), axis=0)
    return A, rank


def _entry_positions(P, rows):
    starts = P.indptr[rows]
    lengths = P.indptr[rows + 1] - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    owner = np.repeat(np.arange(rows.size), lengths)
    return np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths) + starts[owner]


def _restrict(model, entry_mask):
    """Tight bounds after forcing the entries outside ``entry_mask`` to 0."""
    P = model.upper
    lo = np.where(entry_mask, model.lower.data, 0.0)
    up = np.where(entry_mask, model.upper.data, 0.0)
    nnz = np.diff(P.indptr)
    R = P.shape[0]
    slo = np.add.reduceat(lo, P.indptr[:-1]) if R else np.zeros(0)
    sup = np.add.reduceat(up, P.indptr[:-1]) if R else np.zeros(0)
    tl = np.maximum(lo, 1.0 - (np.repeat(sup, nnz) - up))
    tu = np.minimum(up, 1.0 - (np.repeat(slo, nnz) - lo))
    tl = np.where(entry_mask, np.clip(tl, 0.0, 1.0), 0.0)
    tu = np.where(entry_mask, np.clip(np.maximum(tu, tl), 0.0, 1.0), 0.0)
    return tl, tu


# ----------------------------------------------------------------------------- solving
def _converged(l, u, eps, relative):
    g = u - l
    if relative:
        return bool(((g <= eps * np.abs(l)) | (g <= 0) | ((l == 0) & (g <= eps))).all())
    return bool((g <= eps).all())


def _acyclic_layers(model, rows, states_mask):
    """Topological layers of the undecided states over the possible edges (self-loops
    ignored), or None if there is a longer cycle."""
    from .graph import gather_rows as _g

    n = model.n_states
    P = model.upper
    idx = np.flatnonzero(states_mask)
    ind, _, own = _g(P, rows)
    src = model.row_state[rows][own]
    inside = states_mask[ind] & (ind != src)
    outdeg = np.bincount(src[inside], minlength=n)
    T = sp.csr_matrix((np.ones(int(inside.sum())), (ind[inside], src[inside])), shape=(n, n))
    layer = np.full(n, -1, np.int64)
    frontier = idx[outdeg[idx] == 0]
    L = 0
    done = 0
    while frontier.size:
        layer[frontier] = L
        done += frontier.size
        ii, dd, _ = _g(T, frontier)
        preds = np.unique(ii)
        if preds.size:
            w = np.bincount(np.searchsorted(preds, ii), weights=dd,
                            minlength=preds.size).astype(np.int64)
            outdeg[preds] -= w
        frontier = preds[(outdeg[preds] == 0) & (layer[preds] == -1) & states_mask[preds]]
        L += 1
    if done < idx.size:
        return None
    return layer


def _wide_self_loop_rows(model):
    """Per row: whether it has a self-loop whose interval is not a point (cached)."""
    d = model.__dict__
    if "_wide_self_rows" not in d:
        P = model.upper
        lo, up = model.tight_bounds
        own = np.repeat(model.row_state, np.diff(P.indptr))
        wide = (P.indices == own) & (up - lo > 0)
        nr = nnz_rows(P)
        object.__setattr__(model, "_wide_self_rows",
                           np.bincount(nr[wide], minlength=P.shape[0]) > 0)
    return d["_wide_self_rows"]


def _self_loop_ok(model, rows):
    """Whether every self-loop among ``rows`` is a point (then it can be divided out)."""
    return not bool(_wide_self_loop_rows(model)[rows].any())


def _layers_for(model, rows, states_mask):
    """Topological layers valid for the undecided states ``states_mask``: the layering of
    the whole graph (computed once per model and cached; successors are always in lower
    layers, so it orders every subset too), or, when the whole graph has longer cycles, a
    layering of the subset; None if the subset has one."""
    d = model.__dict__
    if "_robust_layers" not in d:
        allr = np.arange(model.n_choices)
        full = _acyclic_layers(model, allr, np.ones(model.n_states, bool))
        object.__setattr__(model, "_robust_layers", full)
    full = d["_robust_layers"]
    if full is not None:
        return full
    return _acyclic_layers(model, rows, states_mask)


def _acyclic_solve(model, rows, maybe, x, nature, ctrl, b, layer, entry_mask=None):
    """One backward pass over the layers (exact up to rounding), with one operator whose
    rows are sorted by layer, evaluated a layer's slice at a time.  Point self-loops of
    probability c are divided out: x = rest / (1 - c); rows that only loop are worth 0 and
    never chosen by a maximising controller."""
    P = model.upper
    lo_t, _ = model.tight_bounds if entry_mask is None else _restrict(model, entry_mask)
    rs_all = model.row_state
    row_layer = layer[rs_all[rows]]
    order = np.argsort(row_layer, kind="stable")
    rows_sorted = rows[order]
    b_sorted = b[order]
    bounds = np.searchsorted(row_layer[order], np.arange(int(layer.max(initial=-1)) + 2))
    pos = _entry_positions(P, rows_sorted)
    own = np.repeat(rs_all[rows_sorted], np.diff(P.indptr)[rows_sorted])
    self_e = P.indices[pos] == own
    nr = np.repeat(np.arange(rows_sorted.size), np.diff(P.indptr)[rows_sorted])
    c_self = np.bincount(nr[self_e], weights=lo_t[pos][self_e], minlength=rows_sorted.size)
    op = RobustBellman(model, rows_sorted, nature, None, b_sorted, entry_mask)
    den = 1.0 - c_self
    dead_all = c_self >= 1.0 - 1e-15
    x = x.copy()
    x[op.states] = 0.0                   # the self-loop parts are divided out below
    choice_rows = np.full(model.n_states, -1, np.int64)
    st_bounds = np.searchsorted(op.starts, bounds)
    bad = -np.inf if ctrl != "min" else np.inf
    red_f = None if ctrl is None else (np.maximum if ctrl == "max" else np.minimum)
    for L in range(len(bounds) - 1):
        a, bb = int(bounds[L]), int(bounds[L + 1])
        if a == bb:
            continue
        q = op.q(x, a=a, b=bb)
        dead = dead_all[a:bb]
        with np.errstate(divide="ignore", invalid="ignore"):
            val = np.where(dead, 0.0, q / np.where(dead, 1.0, den[a:bb]))
        s0, s1 = int(st_bounds[L]), int(st_bounds[L + 1])
        starts = op.starts[s0:s1] - a
        states = op.states[s0:s1]
        if red_f is None:
            x[states] = val[starts]
            choice_rows[states] = rows_sorted[a + starts]
            continue
        if ctrl == "min":
            # staying forever in a state is worth 0 (no reward) to a minimiser
            v2 = np.where(dead, np.where(b_sorted[a:bb] > 0, np.inf, 0.0), val)
        else:
            v2 = np.where(dead, bad, val)
        red = red_f.reduceat(v2, starts)
        red = np.where(np.isinf(red) & (red < 0), 0.0, red)
        x[states] = red
        owner = op.row_owner[a:bb] - s0
        good = (~dead | (ctrl == "min")) & (v2 == red[owner])
        idx = np.where(good, np.arange(bb - a), bb - a)
        first = np.minimum.reduceat(idx, starts)
        first = np.where(first >= bb - a, starts, first)
        choice_rows[states] = rows_sorted[a + first]
    return x, choice_rows


def _solve(model, maybe, known, nature, ctrl, env, *, b_rows=None, kind="prob",
           allowed_rows=None, entry_mask=None, layer=None):
    """Values on ``maybe`` with ``known`` elsewhere.  Returns (x, l, u, accuracy, method,
    iterations, controller rows)."""
    n = model.n_states
    rs = model.row_state
    rows_mask = maybe[rs]
    if allowed_rows is not None:
        rows_mask &= allowed_rows
    rows = np.flatnonzero(rows_mask)
    b = np.zeros(rows.size) if b_rows is None else b_rows[rows]
    base = np.where(maybe, 0.0, known).astype(float)
    if not maybe.any():
        return base, base, base, "exact", "precomputation", 0, np.full(n, -1, np.int64)
    if layer is None and env.method in ("auto", "acyclic", "topological") and \
            _self_loop_ok(model, rows):
        layer = _layers_for(model, rows, maybe)
    if layer is not None:
        x, ch = _acyclic_solve(model, rows, maybe, base, nature, ctrl, b, layer, entry_mask)
        return x, x, x, "exact", "acyclic (robust)", int(layer.max()) + 1, ch
    if env.method == "acyclic":
        raise UnsupportedError("the acyclic method needs a model whose only cycles are "
                               "self-loops (with point probabilities)")
    # the iteration runs on the columns of the states with rows (0..m-1, in state order)
    # and one column per distinct value of the other states (known, or without rows): the
    # iterates are contiguous vectors, updated in place, with no gather or scatter per step
    act = np.unique(rs[rows])
    m = act.size
    rest = np.ones(n, bool)
    rest[act] = False
    consts, which = np.unique(base[rest], return_inverse=True)
    col_of = np.empty(n, np.int64)
    col_of[act] = np.arange(m)
    col_of[rest] = m + which
    op = RobustBellman(model, rows, nature, ctrl, b, entry_mask,
                       columns=(col_of, m + consts.size))
    eps, rel = env.precision, env.relative
    z_lo = np.concatenate([base[act], consts])
    lo_v = z_lo[:m]
    if kind == "prob":
        z_up = np.concatenate([np.ones(m), consts])
        up_v = z_up[:m]
        upper_known = True
    else:
        upper_known = False

    def full(z):
        out = base.copy()
        out[act] = z[:m]
        return out

    def done(z_l, z_u, method):
        lo, up = full(z_l), full(z_u)
        up = np.maximum(up, lo)
        ch = _ctrl_rows(op, z_l, ctrl, n, act)
        return (lo + up) / 2, lo, up, "bounded", method, it, ch

    it = 0
    inner = 0.1 * eps          # optimistic phase: iterate until steps are this small ...
    # the side a fixed resolution bounds soundly iterates through nature's cached
    # resolution with its optimality checked only now and then (a maximising nature: the
    # lower iterate; a minimising one: the upper); the other side and the certification
    # take exact robust steps
    stale_lo = _AMORTISE and nature == "max"
    stale_up = _AMORTISE and nature == "min"
    # amortised with a maximising nature, the upper bound comes from the certification
    # alone (the exact upper iterate would cost more than everything else); after two
    # failed certifications the upper iterate joins.  (A minimising nature: below.)
    iterate_up = upper_known and not _AMORTISE
    # a minimising nature's reach probabilities: only the upper iterate, through stale
    # resolutions (each step is at least the robust one, so it stays above the value), and
    # the lower bound from one verified guess below it (:func:`_certify_lower`); after two
    # failed guesses the exact lower iterate (from 0) takes over, as before
    opt_lo = (_AMORTISE and _OPTIMISTIC_LOWER and nature == "min" and kind == "prob"
              and b_rows is None and entry_mask is None)
    if opt_lo:
        lo_known = np.flatnonzero(z_lo[m:] > 0) + m     # known columns of positive value
    failed = 0
    d = np.empty(m)
    # the changes are tested every few iterations (their cost is that of a fraction of a
    # step), and when a test finds small steps from a stale resolution, at the next one
    next_test, last = 2, None
    while it < env.max_iterations:
        it += 1
        if opt_lo:
            nl = op(z_up, "up", True)
            testing = it >= next_test
            if testing:
                np.subtract(nl, up_v, out=d)
            np.minimum(up_v, nl, out=up_v)
        else:
            nl = op(z_lo, "lo", stale_lo)
            testing = it >= next_test
            if testing:
                np.subtract(nl, lo_v, out=d)
            np.maximum(lo_v, nl, out=lo_v)
        if iterate_up and not opt_lo:
            np.minimum(up_v, op(z_up, "up", stale_up), out=up_v)
            if testing:
                if (lo_v > up_v + 1e-9).any():
                    s = int(act[np.flatnonzero(lo_v > up_v + 1e-9)[0]])
                    raise NumericalError("robust interval iteration: bounds crossed at "
                                         f"state {s}")
                if _converged(lo_v, up_v, eps, rel):
                    return done(z_lo, z_up, "interval (robust)")
        if not testing:
            continue
        next_test = it + _TEST_EVERY
        dmax = max(float(d.max()), -float(d.min())) if m else 0.0
        # how far the iterate still is from its limit: about dmax * r / (1 - r) at a
        # contraction r per step (estimated from the last test); the certification's guess
        # is lo + eps / 4, so the steps must be well below eps (1 - r) / r first
        goal = inner
        if last is not None and 0 < dmax < last[1]:
            r = (dmax / last[1]) ** (1.0 / (it - last[0]))
            goal = min(inner, max(0.2 * eps * (1 - r) / r, inner / 100))
        last = (it, dmax)
        if _small(d, nl, goal, rel, dmax):
            if opt_lo:
                if not op.stale_fresh("up"):
                    next_test = it + 1        # (the next call checks the resolution)
                    continue
                z_l = _certify_lower(op, z_up, m, eps, rel, ctrl, model, act, col_of,
                                     rows, lo_known)
                if z_l is not None:
                    return done(z_l, z_up, "interval (robust, verified lower bound)")
                inner = max(goal / 3, 1e-16)
                failed += 1
                if failed >= 2:
                    opt_lo = False            # the exact lower iterate from 0, as before
                    iterate_up = True
                continue
            if stale_lo and not op.stale_fresh("lo"):
                next_test = it + 1            # (the next call checks the resolution)
                continue
            # ... then verify a guess above (Hartmanns & Kaminski); on failure iterate on
            # with a smaller step threshold
            z_u = _certify(op, z_lo, m, eps, rel)
            if z_u is not None:
                if upper_known:
                    np.minimum(z_u, z_up, out=z_u)
                return done(z_lo, z_u, "interval (robust, verified upper bound)")
            inner = max(goal / 3, 1e-16)
            failed += 1
            iterate_up = upper_known and (not _AMORTISE or failed >= 2)
        if kind != "prob" and not float(lo_v.max(initial=0.0)) <= 1e300:
            # (probabilities stay in [0, 1]; expected rewards may grow without bound)
            raise NumericalError("values overflow: expected rewards are not finite")
    gap = float(np.max(up_v - lo_v)) if upper_known else float("nan")
    raise NotConvergedError(f"robust interval iteration did not reach precision {eps:g} in "
                            f"{env.max_iterations} iterations (largest gap {gap:.3g})",
                            iterations=env.max_iterations, residual=gap)


#: :func:`_solve` tests the iterates' changes every this many iterations
_TEST_EVERY = 4


def _small(d, nl, inner, rel, dmax):
    """Whether every change ``d`` of the last step is within ``inner`` (relative to the new
    values ``nl`` with ``rel``), or zero (``dmax``: the largest ``|d|``); a few reductions
    decide most calls."""
    if not rel or dmax == 0:
        return dmax <= inner
    if dmax > inner * max(float(nl.max()), -float(nl.min())):
        return False                  # (the largest change exceeds it at its own state)
    ad = np.abs(d)
    return bool(((ad <= inner * np.abs(nl)) | (ad == 0)).all())


def _check_slack(op):
    """The relative rounding allowance of one exact robust step's check (the longest row
    or interval group)."""
    kmax = max((g[1].shape[0] for g in op.groups), default=1)
    kmax = max(kmax, int(np.diff(op.L.indptr).max(initial=1)))
    return 4 * (kmax + 2) * UNIT_ROUNDOFF


def _guess_delta(x, eps, rel, frac):
    """The offset of a certification guess from the iterate ``x``: ``frac`` of the
    precision, at least 64 ulps."""
    delta = (eps * np.abs(x) if rel else np.full_like(x, eps)) * frac
    delta = np.maximum(delta, 64 * np.spacing(np.maximum(np.abs(x), 1e-300)))
    if rel:
        delta = np.where(x == 0, eps * frac, delta)
    return delta


def _certify(op, z, m, eps, rel, rounds=200):
    """Find u >= lo with Phi(u) <= u (then u bounds the least fixpoint from above) from
    guesses lo + delta, iterating u <- Phi(u) while the check fails (``z``: the lower
    iterate on the operator's columns, its first ``m`` the states with rows).  The exact
    steps start from the resolution of the lower iterate's slot."""
    xs = z[:m]
    c_slack = _check_slack(op)
    thr = np.empty(m)
    for frac in (0.25, 0.05, 0.01):
        delta = _guess_delta(xs, eps, rel, frac)
        u = z.copy()
        uv = u[:m]
        np.add(xs, delta, out=uv)
        op.seed_slot("certify", "lo")
        fewest, stuck = m + 1, 0
        for _ in range(rounds):
            fu = op(u, "certify")
            np.abs(uv, out=thr)
            np.maximum(thr, 1e-300, out=thr)
            thr *= c_slack
            thr += uv
            viol = int(np.count_nonzero(fu > thr))
            if not viol:
                # bounds must still be within the precision
                if _converged(xs, uv, eps, rel):
                    return u
                break
            np.copyto(uv, fu)
            if (uv < xs).any():
                break
            # the guess is below the value where it fails, and then u <- Phi(u) only climbs
            # towards it: when the number of failing states has not gone down for 10
            # rounds, ``lo`` lags too far behind for any smaller guess (iterate on instead)
            if viol < fewest:
                fewest, stuck = viol, 0
            else:
                stuck += 1
                if stuck >= _CERTIFY_STUCK:
                    return None
    return None


def _certify_lower(op, z, m, eps, rel, ctrl, model, act, col_of, rows, lo_known,
                   rounds=200):
    """For a minimising nature: find l <= u with l <= Phi(l) on the maybe-states and within
    the precision of ``u`` (``z``: the upper iterate on the operator's columns), from
    guesses u - delta clipped at 0, iterating l <- Phi(l) while the check fails; None if
    none is found.  Exact robust steps (from a copy of the upper iterate's resolution).

    Why l is then below the value x (Park induction, made sound by uniqueness): with the
    controller minimising too (or absent), take the memoryless strategy sigma (rows and
    resolutions) greedy for x.  Then l <= Phi(l) <= P_sigma l + b and x = P_sigma x + b, so
    w = l - x satisfies w <= P_sigma w, with w = 0 on the known states.  sigma's value is x
    (x is a fixpoint of its step and the least over all strategies), and every maybe-state
    has x > 0 (``robust_prob0`` removed the states of value 0), so no set of maybe-states is
    closed under sigma: P_sigma is transient there, w <= P_sigma^k w -> 0, l <= x.
    With a maximising controller end components break this (a self-loop row makes any
    value a fixpoint), so the controller's rows are fixed to tau, its optimal rows for u:
    the check is l <= Phi_tau(l) (nature alone), the argument above applies to the value
    x_tau <= x of tau on the states where x_tau > 0 (a backward attractor of the known
    positive states through tau's rows, every resolution), and l is 0 on the others."""
    us = z[:m]
    c_slack = _check_slack(op)
    tau = None
    zero = np.zeros(0, np.int64)
    if ctrl == "max" and op.n_rows > op.starts.size:
        q = op.q(z)
        v = op.reduce(q)
        g_rows = op.argopt(q, v, tol=0.0)             # the first optimal row per state
        tau = np.searchsorted(op.rows, g_rows)
        row_ok = np.zeros(model.upper.shape[0], bool)
        row_ok[g_rows] = True
        st = _RowStats(model)
        Z0 = np.zeros(model.n_states, bool)
        Z0[np.flatnonzero(np.isin(col_of, lo_known))] = True
        Z0[act] = False
        cand = np.zeros(model.n_states, bool)
        cand[act] = True
        reach = _Attractor(model, st, Z0, "must").run(cand, row_ok, True)
        zero = col_of[act[~reach[act]]]
        if zero.size and not _converged(np.zeros(zero.size), us[zero], eps, rel):
            return None          # (l = 0 there is not within the precision of u)
    thr = np.empty(m)
    for frac in (0.25, 0.05, 0.01):
        delta = _guess_delta(us, eps, rel, frac)
        lz = z.copy()
        lv = lz[:m]
        np.subtract(us, delta, out=lv)
        np.maximum(lv, 0.0, out=lv)
        lv[zero] = 0.0
        op.seed_slot("certify_lo", "up")
        fewest, stuck = m + 1, 0
        for _ in range(rounds):
            q = op.q_cached(lz, "certify_lo")
            fl = op.reduce(q) if tau is None else q[tau]
            np.abs(lv, out=thr)
            np.maximum(thr, 1e-300, out=thr)
            thr *= -c_slack
            thr += lv
            viol = int(np.count_nonzero(fl < thr))
            if not viol:
                if _converged(lv, us, eps, rel):
                    return lz
                break
            np.copyto(lv, fl)
            lv[zero] = 0.0
            if (lv > us).any():
                break
            # the guess is above the value where it fails; when the number of failing
            # states has not gone down for a while, ``u`` is too far above (iterate on)
            if viol < fewest:
                fewest, stuck = viol, 0
            else:
                stuck += 1
                if stuck >= _CERTIFY_STUCK:
                    return None
    return None


#: whether :func:`_solve` obtains a minimising nature's lower bound from a verified guess
#: below the (stale-step) upper iterate instead of iterating it (benchmarks compare)
_OPTIMISTIC_LOWER = True


#: :func:`_certify` gives up when the number of states failing the check has not gone down
#: in this many rounds
_CERTIFY_STUCK = 10


def _ctrl_rows(op, x, ctrl, n, states=None):
    """Per state the controller's optimal row against ``x`` (-1 without rows); ``states``:
    the state of each of the operator's states when those are columns."""
    ch = np.full(n, -1, np.int64)
    if op.n_rows == 0:
        return ch
    q = op.q(x)
    v = op.reduce(q)
    at = op.states if states is None else states[op.states]
    ch[at] = op.argopt(q, v, tol=1e-12 * max(1.0, float(np.abs(v).max(initial=0))))
    return ch


def _scheduler_from_rows(model, choice_rows, fallback=None):
    gs = model.group_starts
    ch = np.where(choice_rows >= 0, choice_rows - gs[:-1], 0 if fallback is None else fallback)
    return Scheduler(np.asarray(ch, np.int64))


def _stay_first(model, inside_rows):
    from .graph import group_first
    first = group_first(model, inside_rows)
    return np.where(first >= 0, first - model.group_starts[:-1], 0)


# ----------------------------------------------------------------------------- queries
def robust_until_probabilities(model: IntervalModel, phi: np.ndarray, psi: np.ndarray, *,
                               nature: str, ctrl: str | None = None,
                               env: SolverEnv | None = None,
                               scheduler: bool = False) -> NumericResult:
    """P(phi U psi) per state, optimised by the controller (``ctrl``, interval MDPs) and
    then by nature (``nature``) over the resolutions of the intervals.

    >>> import numpy as np
    >>> from mcadas.models import IntervalDtmc
    >>> m = IntervalDtmc.from_arrays(3, [0, 0, 1, 2], [1, 2, 1, 2], [0.1, 0.8, 1, 1],
    ...                              [0.2, 0.9, 1, 1], initial_states=[0])
    >>> goal = np.array([False, True, False])
    >>> [float(robust_until_probabilities(m, np.ones(3, bool), goal, nature=o).values[0])
    ...  for o in ("min", "max")]
    [0.1, 0.2]
    """
    env = resolve_env(env)
    ctrl, nature = _check_opts(model, ctrl, nature)
    phi = _mask(model, phi, "phi")
    psi = _mask(model, psi, "psi")
    cr = ctrl != "min"
    nr_ = nature == "max"
    layer = None
    if env.method in ("auto", "acyclic", "topological"):
        und = phi & ~psi
        rows = np.flatnonzero(und[model.row_state])
        if _self_loop_ok(model, rows):
            layer = _layers_for(model, rows, und)
    if layer is not None:
        # acyclic apart from point self-loops: the backward pass is exact without the graph
        # precomputations (a state that cannot reach psi simply gets 0)
        no, yes = ~phi & ~psi, psi
    else:
        no = robust_prob0(model, phi, psi, ctrl_reach=cr, nature_reach=nr_)
        yes = robust_prob1(model, phi, psi, ctrl_reach=cr, nature_reach=nr_, no=no)
    maybe = ~(yes | no)
    x, l, u, acc, meth, it, ch = _solve(model, maybe, yes.astype(float), nature, ctrl, env,
                                        layer=layer)
    x, l, u = np.clip(x, 0, 1), np.clip(l, 0, 1), np.clip(u, 0, 1)
    sched = None
    if scheduler and model.is_mdp:
        # maybe: the optimal rows; no (avoiding controller): a row that stays in no;
        # yes (reaching controller): a row that stays in yes
        fallback = np.zeros(model.n_states, np.int64)
        st = _RowStats(model)
        if not cr:
            stay = (~st.may_hit(~no)) if nr_ else st.can_avoid(~no)
            fallback = np.where(no, _stay_first(model, stay), fallback)
        elif (yes & ~psi).any():
            stay = (~st.may_hit(~yes)) if not nr_ else st.can_avoid(~yes)
            fallback = np.where(yes & ~psi, _stay_first(model, stay), fallback)
        sched = _scheduler_from_rows(model, ch, fallback)
    return NumericResult(x, l, u, acc, meth, it, sched)


def robust_reachability_probabilities(model: IntervalModel, target: np.ndarray, **kw: Any
                                      ) -> NumericResult:
    """P(F target): :func:`robust_until_probabilities` with phi = true."""
    return robust_until_probabilities(model, np.ones(model.n_states, bool), target, **kw)


def robust_next_probabilities(model: IntervalModel, psi: np.ndarray, *, nature: str,
                              ctrl: str | None = None,
                              scheduler: bool = False) -> NumericResult:
    """P(X psi): one robust step, exact."""
    ctrl, nature = _check_opts(model, ctrl, nature)
    psi = _mask(model, psi, "psi")
    op = RobustBellman(model, np.arange(model.n_choices), nature, ctrl)
    q = op.q(psi.astype(float))
    v = np.clip(op.reduce(q), 0, 1)
    sched = None
    if scheduler and model.is_mdp:
        sched = _scheduler_from_rows(model, _full_rows(op, q, v, model.n_states))
    return NumericResult(v, v, v, Accuracy.EXACT, "one step (robust)", 1, sched)


def _full_rows(op, q, v, n):
    ch = np.full(n, -1, np.int64)
    ch[op.states] = op.argopt(q, v)
    return ch


def robust_bounded_until_probabilities(model: IntervalModel, phi: np.ndarray, psi: np.ndarray,
                                       k: int, *, nature: str, ctrl: str | None = None,
                                       scheduler: bool = False, lower_steps: int = 0,
                                       env: SolverEnv | None = None) -> NumericResult:
    """P(phi U<=k psi) (after ``lower_steps`` steps of phi): k robust steps, exact."""
    ctrl, nature = _check_opts(model, ctrl, nature)
    phi = _mask(model, phi, "phi")
    psi = _mask(model, psi, "psi")
    n = model.n_states
    if k is None:
        res = robust_until_probabilities(model, phi, psi, nature=nature, ctrl=ctrl, env=env,
                                         scheduler=False)
        y, lo, up = res.values.copy(), res.lower.copy(), res.upper.copy()
        acc, meth, iters = res.accuracy, res.method, res.iterations
        decisions = []
    else:
        maybe = phi & ~psi
        rows = np.flatnonzero(maybe[model.row_state])
        op = RobustBellman(model, rows, nature, ctrl)
        y = psi.astype(float)
        decisions = []
        for _ in range(k):
            q = op.q_cached(y, "y")
            v = op.reduce(q)
            if scheduler and model.is_mdp:
                decisions.append(_full_rows(op, q, v, n))
            y = y.copy()
            y[op.states] = v
        lo = up = None
        acc, meth, iters = Accuracy.EXACT, "bounded (robust)", k
    if lower_steps:
        full = RobustBellman(model, np.arange(model.n_choices), nature, ctrl)
        for _ in range(lower_steps):
            y = np.where(phi, full(y), 0.0)
            if lo is not None:
                lo = np.where(phi, full(lo), 0.0)
                up = np.where(phi, full(up), 0.0)
    y = np.clip(y, 0, 1)
    sched = None
    if scheduler and model.is_mdp and decisions and not lower_steps:
        gs = model.group_starts
        full_ch = [np.where(d >= 0, d - gs[:-1], 0) for d in reversed(decisions)]
        changes = []
        for a, b in itertools.pairwise(full_ch):
            diff = np.flatnonzero(a != b)
            changes.append((diff, b[diff]))
        sched = StepScheduler(k, full_ch[0], tuple(changes))
    return NumericResult(y, y if lo is None else np.clip(lo, 0, 1),
                         y if up is None else np.clip(up, 0, 1), acc, meth, iters, sched)


# ----------------------------------------------------------------------------- rewards
def robust_row_rewards(model, name=None):
    """Expected reward per row of a reward structure (as :func:`engine.row_rewards`)."""
    from .rewards import row_rewards
    return row_rewards(model, name)


def robust_reachability_rewards(model: IntervalModel, rewards: np.ndarray, target: np.ndarray,
                                *, nature: str,
                                ctrl: str | None = None, env: SolverEnv | None = None,
                                scheduler: bool = False) -> NumericResult:
    """Expected reward until ``target`` (infinite where a reward-maximising player can keep
    the probability of reaching it below 1), optimised by the controller then nature."""
    env = resolve_env(env)
    ctrl, nature = _check_opts(model, ctrl, nature)
    target = _mask(model, target, "target")
    rew = np.asarray(rewards, float)
    n = model.n_states
    true = np.ones(n, bool)
    # reach with probability 1 when the reward minimisers reach and the maximisers avoid
    cr = ctrl == "min"
    nr_ = nature == "min"
    no = robust_prob0(model, true, target, ctrl_reach=cr, nature_reach=nr_)
    one = robust_prob1(model, true, target, ctrl_reach=cr, nature_reach=nr_, no=no)
    inf = ~one
    maybe = one & ~target
    st = _RowStats(model)
    entry_mask = None
    allowed = None
    if inf.any():
        if nature == "max":
            bad = st.may_hit(inf)
        else:
            bad = st.must_hit(inf)
            # a minimising nature stays clear of the infinite states where it can
            entry_mask = ~inf[model.upper.indices]
        allowed = ~bad
    if nature == "min" and ctrl in (None, "min"):
        # the reward minimisers (nature, and the controller if any) choose together: collapse
        # their zero-reward end components, where the least fixpoint would count staying
        # forever as 0 instead of infinite
        C = _joint_zero_reward_ecs(model, maybe, allowed, rew, entry_mask)
        if (C >= 0).any():
            return _collapsed_rewards(model, rew, target, C, allowed, entry_mask, env,
                                      scheduler)
    elif _holdable_zero_reward(model, maybe, allowed, rew).any():
        return _mixed_rewards(model, rew, target, inf, maybe, allowed, entry_mask, ctrl,
                              nature, env, scheduler)
    x, l, u, acc, meth, it, ch = _solve(model, maybe, np.zeros(n), nature, ctrl, env,
                                        b_rows=rew, kind="reward", allowed_rows=allowed,
                                        entry_mask=entry_mask)
    for arr in (x, l, u):
        arr[inf] = np.inf
    sched = _scheduler_from_rows(model, ch) if scheduler and model.is_mdp else None
    return NumericResult(x, l, u, acc, meth, it, sched)


def _mixed_rewards(model, rew, target, inf, maybe, allowed, entry_mask, ctrl, nature, env,
                   scheduler):
    """Rminmax / Rmaxmin when the controller and nature together can hold the play in a
    zero-reward end component, one wanting to stay (staying forever never reaches the
    target: infinite) and the other to leave.  Iterating from 0 there converges to the
    least fixpoint, which counts staying as 0; the value is the *greatest* finite fixpoint
    (every finite x <= Phi(x) with x = 0 on the target is <= the value: play the greedy
    strategy of the maximiser for x, and against it x bounds the reward of every strategy of
    the minimiser that reaches the target, the only ones with a finite reward).

    Solved by strategy iteration over the reward *minimiser* (the controller of Rminmax,
    nature in Rmaxmin), from a strategy that reaches the target almost surely against
    everything (the attractor of the graph precomputation): each strategy is evaluated
    exactly by the maximiser's best response (a one-player problem without this difficulty:
    an interval DTMC with nature maximising, or a point MDP with the controller maximising),
    and improved where some choice is better by more than the evaluation's error.  Each
    evaluation bounds the value from one side by definition (a fixed minimiser strategy);
    the other side comes from fixing the maximiser's greedy strategy against the final
    values and solving the minimiser's one-player problem, with its own zero-reward end
    components handled (a point MDP with the controller minimising, or an interval DTMC with
    nature minimising, collapsed).  Both bounds are sound whatever the strategies; they
    meet when the strategies are optimal."""
    from .rewards import reachability_rewards

    n = model.n_states
    rs = model.row_state
    rows = np.flatnonzero(maybe[rs] & (np.ones(model.n_choices, bool) if allowed is None
                                       else allowed))
    b = rew[rows]
    st = _RowStats(model)
    one = ~inf
    iters = 0
    # the two sides come from separate solves: each within a quarter of the precision
    sub = env.with_(precision=max(env.precision / 4, 1e-14))
    if ctrl == "min":
        # the controller minimises: strategies are rows; nature's best response maximises
        sigma = _ctrl_attractor(model, st, one, target, rows)
        if (sigma[maybe] < 0).any():
            raise NumericalError("robust rewards: no attractor row for a state of finite "
                                 "value (graph precomputation inconsistent)")
        op = RobustBellman(model, rows, "max", "min", b)
        local = np.full(model.n_choices, -1, np.int64)
        local[rows] = np.arange(rows.size)
        best_u = np.full(n, np.inf)
        for _ in range(4 * model.n_choices + 10):
            ev = robust_reachability_rewards(_choice_idtmc(model, maybe, sigma, rew, target),
                                             _choice_rewards(model, maybe, sigma, rew),
                                             target, nature="max", env=sub)
            iters += ev.iterations
            best_u = np.minimum(best_u, ev.upper)
            v = np.where(maybe, ev.values, 0.0)
            q = op.q(v)
            cand = op.argopt(q, op.reduce(q))
            tol = float(np.max((ev.upper - ev.lower)[maybe], initial=0.0)) + \
                1e-12 * max(1.0, float(np.abs(v).max(initial=0.0)))
            cur = q[local[sigma[op.states]]]
            better = q[local[cand]] < cur - tol
            if not better.any():
                break
            sigma[op.states[better]] = cand[better]
        # nature's greedy resolution against the values, then the controller alone (min)
        dist = op.resolution(v)
        mdp, mrew = _resolution_mdp(model, maybe, rows, dist, rew)
        cert = reachability_rewards(mdp, mrew, target, opt="min", env=sub)
        iters += cert.iterations
        lower, upper = cert.lower, best_u
        choice = sigma
    else:
        # nature minimises: strategies are resolutions; the controller maximises
        rank = _nature_attractor_rank(model, st, one, target)
        op = RobustBellman(model, rows, "min", None, b, entry_mask)
        dist = op.resolution(np.where(one, rank, 0.0))
        best_u = np.full(n, np.inf)
        v = np.zeros(n)
        for _ in range(4 * model.n_choices + 10):
            mdp, mrew = _resolution_mdp(model, maybe, rows, dist, rew)
            ev = reachability_rewards(mdp, mrew, target, opt="max", env=sub)
            iters += ev.iterations
            best_u = np.minimum(best_u, ev.upper)
            if not np.isfinite(ev.values[maybe]).all():
                break                       # (not expected: improvements stay proper)
            v = np.where(maybe, ev.values, 0.0)
            q = op.q(v)
            cur = dist @ v + b
            tol = float(np.max((ev.upper - ev.lower)[maybe], initial=0.0)) + \
                1e-12 * max(1.0, float(np.abs(v).max(initial=0.0)))
            better = q < cur - tol
            if not better.any():
                break
            new = op.resolution(v)
            pick = np.repeat(better, np.diff(new.indptr))
            dist.data[pick] = new.data[pick]
        # the controller's greedy rows against the values, then nature alone (min)
        ctl = RobustBellman(model, rows, "min", "max", b, entry_mask)
        qc = ctl.q(v)
        choice = np.full(n, -1, np.int64)
        choice[ctl.states] = ctl.argopt(qc, ctl.reduce(qc))
        cert = robust_reachability_rewards(_choice_idtmc(model, maybe, choice, rew, target),
                                           _choice_rewards(model, maybe, choice, rew),
                                           target, nature="min", env=sub)
        iters += cert.iterations
        lower, upper = cert.lower, best_u
    lower = np.where(maybe, lower, 0.0)
    upper = np.where(maybe, np.maximum(upper, lower), 0.0)
    lower[inf] = upper[inf] = np.inf
    if not _converged(lower[maybe], upper[maybe], env.precision, env.relative):
        gap = float(np.max(upper[maybe] - lower[maybe]))
        raise NotConvergedError(f"R{ctrl}{nature}: strategy iteration stopped with bounds "
                                f"{gap:.3g} apart (precision {env.precision:g})",
                                iterations=iters, residual=gap)
    values = np.where(np.isinf(lower), np.inf, (lower + upper) / 2)
    sched = None
    if scheduler:
        ch = np.where(choice >= 0, choice, -1)
        sched = _scheduler_from_rows(model, ch)
    return NumericResult(values, lower, upper, "bounded",
                         f"strategy iteration (robust R{ctrl}{nature}, zero-reward end "
                         f"components)", iters, sched)


def _choice_idtmc(model, maybe, choice, rew, target):
    """The interval DTMC of the controller's rows ``choice`` (global, per state) on ``maybe``;
    the other states loop (the target at no cost, the rest at cost 1: never finite)."""
    from ..models.interval import IntervalDtmc

    n = model.n_states
    P = model.upper
    lo_all, up_all = model.lower, model.upper
    ms = np.flatnonzero(maybe)
    rr = choice[ms]
    pos = _entry_positions(P, rr)
    cnt = np.diff(P.indptr)[rr]
    src = np.concatenate([np.repeat(ms, cnt), np.flatnonzero(~maybe)])
    dst = np.concatenate([P.indices[pos], np.flatnonzero(~maybe)])
    lo = np.concatenate([lo_all.data[pos], np.ones(int((~maybe).sum()))])
    up = np.concatenate([up_all.data[pos], np.ones(int((~maybe).sum()))])
    order = np.argsort(src, kind="stable")
    return IntervalDtmc.from_arrays(n, src[order], dst[order], lo[order], up[order],
                                    initial_states=[0])


def _choice_rewards(model, maybe, choice, rew):
    out = np.where(maybe, 0.0, 1.0)
    ms = np.flatnonzero(maybe)
    out[ms] = rew[choice[ms]]
    return out


def _resolution_mdp(model, maybe, rows, dist, rew):
    """The point MDP whose rows are ``rows`` (global, of states in ``maybe``) with nature's
    distributions ``dist`` (one row each), and a self-loop for every other state (at cost 0;
    none of them is reached from ``maybe``'s rows with an infinite value).  Returns (mdp,
    rewards)."""
    from ..models.model import Mdp

    n = model.n_states
    rs = model.row_state
    other = np.flatnonzero(~maybe)
    owner = np.concatenate([rs[rows], other])
    order = np.argsort(owner, kind="stable")
    D = dist.tocoo()
    k = rows.size
    r_e = np.concatenate([D.row, k + np.arange(other.size)])
    c_e = np.concatenate([D.col, other])
    p_e = np.concatenate([D.data, np.ones(other.size)])
    rank = np.empty(order.size, np.int64)
    rank[order] = np.arange(order.size)
    keep = p_e > 0
    mdp = Mdp.from_arrays(n, owner[order], rank[r_e[keep]], c_e[keep], p_e[keep],
                          initial_states=[0])
    mrew = np.concatenate([rew[rows], np.zeros(other.size)])[order]
    return mdp, mrew


def _ctrl_attractor(model, st, one, target, rows):
    """Per state, a row (global index; -1 outside ``one & ~target``) of a controller
    strategy that reaches ``target`` almost surely against every resolution: rows that stay
    in ``one`` whatever nature does and must hit the states already attracted."""
    n = model.n_states
    row_ok = np.zeros(model.n_choices, bool)
    row_ok[rows] = True
    row_ok &= ~st.may_hit(~one)
    choice = np.full(n, -1, np.int64)
    Z = target & one
    und = one & ~target
    from .graph import group_first
    while True:
        prog = row_ok & st.must_hit(Z)
        new = und & ~Z & _group_any(model, prog)
        if not new.any():
            break
        first = group_first(model, prog)
        choice[new] = first[new]
        Z = Z | new
    return choice


def _nature_attractor_rank(model, st, one, target):
    """Per state, the layer in which nature (reaching) attracts it to ``target`` against
    every controller row while staying in ``one`` (0 on the target; the greedy resolution
    against these ranks then moves every row's mass towards lower layers)."""
    n = model.n_states
    rank = np.full(n, float(n + 1))
    Z = target & one
    rank[Z] = 0.0
    und = one & ~target
    stay = st.can_avoid(~one)
    layer = 0
    while True:
        layer += 1
        _, up_in, _, _ = st.sums(Z)
        lo_uz = st.sums(one & ~Z)[0]
        prog = stay & (up_in > 0) & (lo_uz < 1 - 1e-9)
        new = und & ~Z & _group_q(model, prog, False)
        if not new.any():
            return rank
        rank[new] = layer
        Z = Z | new


def _holdable_zero_reward(model, maybe, allowed, rew):
    """States of a zero-reward end component that the controller and nature together can
    stay in (greatest fixpoint of "has an allowed zero-reward row with a resolution inside");
    a mixed min/max game there has several fixpoints and iterating from 0 is not sound."""
    rows_ok = maybe[model.row_state] & (rew == 0)
    if allowed is not None:
        rows_ok &= allowed
    C = maybe.copy()
    st = _RowStats(model)
    while True:
        newC = C & _group_any(model, rows_ok & st.can_avoid(~C))
        if (newC == C).all():
            return C
        C = newC


def _joint_zero_reward_ecs(model, maybe, allowed, rew, entry_mask):
    """Maximal end components of the zero-reward rows when the controller and nature both
    minimise (they choose rows and resolutions together): a label per state (-1: none).

    A row belongs to an end component C when some resolution puts all its mass inside C
    (lower bounds outside are 0 and the upper bounds inside add up to 1); its edges are the
    entries with a positive upper bound (all of them can carry mass at once)."""
    from scipy.sparse.csgraph import connected_components

    n = model.n_states
    P = model.upper
    nr = nnz_rows(P)
    lo, up = _tight(model) if entry_mask is None else _restrict(model, entry_mask)
    rows_ok = maybe[model.row_state] & (rew == 0)
    if allowed is not None:
        rows_ok &= allowed
    cand = maybe.copy()
    keep = rows_ok.copy()
    R = P.shape[0]
    while True:
        # rows that can keep all their mass inside the candidates
        into = cand[P.indices]
        lo_out = np.bincount(nr[~into], weights=lo[~into], minlength=R)
        up_in = np.bincount(nr[into], weights=up[into], minlength=R)
        keep &= (lo_out <= 0) & (up_in >= 1 - 1e-12) & cand[model.row_state]
        cand &= _group_any(model, keep)
        e = keep[nr] & cand[P.indices] & (up > 0)
        G = sp.csr_matrix((np.ones(int(e.sum())), (model.row_state[nr[e]], P.indices[e])),
                          shape=(n, n))
        _, lab = connected_components(G, directed=True, connection="strong")
        lab = np.where(cand, lab, -1)
        same = lab[P.indices] == lab[model.row_state][nr]
        lo_out = np.bincount(nr[~same], weights=lo[~same], minlength=R)
        up_in = np.bincount(nr[same], weights=up[same], minlength=R)
        nk = keep & (lo_out <= 0) & (up_in >= 1 - 1e-12)
        nc = cand & _group_any(model, nk)
        if (nk == keep).all() and (nc == cand).all():
            break
        keep, cand = nk, nc
    # a component needs an edge inside (a singleton without a self-loop is no cycle)
    e = keep[nr] & cand[P.indices] & (up > 0) & \
        (lab[P.indices] == lab[model.row_state][nr])
    has = np.zeros(n, bool)
    has[model.row_state[nr[e]]] = True
    ok_lab = np.unique(lab[has & cand])
    out = np.where(np.isin(lab, ok_lab) & cand, lab, -1)
    return out


def _collapsed_rewards(model, rew, target, C, allowed, entry_mask, env, scheduler):
    """Expected rewards after collapsing the joint zero-reward end components ``C``.

    Each component becomes one state of an interval MDP whose choices (made by the
    minimisers) are: every other allowed row of its states, with the entries into the
    component merged into one (the interval of a sum of entries is the sum of their
    intervals); and, for every row that can stay inside, a point choice into each successor
    outside with a positive upper bound (staying costs nothing, so leaving with a small
    enough probability each step reaches any such successor at no cost, and a minimiser
    wants a single successor).  States without an allowed row (the target and the infinite
    states) get a self-loop."""
    from ..models.interval import IntervalMdp

    n = model.n_states
    P = model.upper
    nr = nnz_rows(P)
    lo, up = _tight(model) if entry_mask is None else _restrict(model, entry_mask)
    labs = np.unique(C[C >= 0])
    outside = C < 0
    new_id = np.empty(n, np.int64)
    n_out = int(outside.sum())
    new_id[outside] = np.arange(n_out)
    new_id[~outside] = n_out + np.searchsorted(labs, C[~outside])
    nq = n_out + labs.size
    rs = model.row_state
    R = P.shape[0]
    row_ok = np.ones(R, bool) if allowed is None else allowed.copy()
    solved = target | ~_group_any(model, row_ok)       # target and infinite states
    row_ok &= ~solved[rs]
    inC = C[rs] >= 0
    same = (C[P.indices] == C[rs][nr]) & inC[nr]
    lo_out = np.bincount(nr[~same], weights=lo[~same], minlength=R)
    up_in = np.bincount(nr[same], weights=up[same], minlength=R)
    stay = row_ok & inC & (rew == 0) & (lo_out <= 0) & (up_in >= 1 - 1e-12)
    ordinary = row_ok & ~stay
    # new rows: (A) self-loops of solved states, (B) ordinary rows, (C) point exits
    sa = np.flatnonzero(solved)
    rb = np.flatnonzero(ordinary)
    ec = np.flatnonzero(stay[nr] & ~same & (up > 0))
    owner = np.concatenate([new_id[sa], new_id[rs[rb]], new_id[rs[nr[ec]]]])
    orig = np.concatenate([np.full(sa.size, -1), rb, nr[ec]])     # original row behind
    reward = np.concatenate([np.zeros(sa.size), rew[rb], np.zeros(ec.size)])
    order = np.argsort(owner, kind="stable")
    rank = np.empty(order.size, np.int64)
    rank[order] = np.arange(order.size)
    eb = ordinary[nr] & (up > 0)
    pos_b = np.full(R, -1, np.int64)
    pos_b[rb] = rank[sa.size + np.arange(rb.size)]
    rows_e = np.concatenate([rank[np.arange(sa.size)], pos_b[nr[eb]],
                             rank[sa.size + rb.size + np.arange(ec.size)]])
    cols_e = np.concatenate([new_id[sa], new_id[P.indices[eb]], new_id[P.indices[ec]]])
    lo_e = np.concatenate([np.ones(sa.size), lo[eb], np.ones(ec.size)])
    up_e = np.concatenate([np.ones(sa.size), up[eb], np.ones(ec.size)])
    key = rows_e * nq + cols_e
    uk, inv = np.unique(key, return_inverse=True)
    lo_m = np.minimum(np.bincount(inv, weights=lo_e), 1.0)
    up_m = np.minimum(np.bincount(inv, weights=up_e), 1.0)
    q = IntervalMdp.from_arrays(nq, owner[order], uk // nq, uk % nq, lo_m, up_m,
                                initial_states=[0])
    tq = np.zeros(nq, bool)
    tq[new_id[target]] = True
    want = bool(scheduler and model.is_mdp)
    res = robust_reachability_rewards(q, reward[order], tq, nature="min", ctrl="min",
                                      env=env, scheduler=want)
    vals = [np.asarray(v)[new_id] for v in (res.values, res.lower, res.upper)]
    sched = None
    if want:
        from .graph import group_first

        gs = model.group_starts
        chosen = orig[order][q.group_starts[:-1] + res.scheduler.choices][new_id]
        own = np.where(chosen >= 0, rs[np.maximum(chosen, 0)], -1)
        first_stay = group_first(model, stay)
        # the state owning the chosen row plays it; the other states of a component play a
        # staying row (nature, minimising too, moves the play towards the exit)
        ch = np.where(own == np.arange(n), chosen - gs[:-1],
                      np.where(first_stay >= 0, first_stay - gs[:-1], 0))
        sched = Scheduler(np.asarray(ch, np.int64))
    return NumericResult(vals[0], vals[1], vals[2], res.accuracy,
                         res.method + " (zero-reward end components collapsed)",
                         res.iterations, sched)


def _group_any(model, rows):
    return np.logical_or.reduceat(rows, model.group_starts[:-1])


def robust_cumulative_rewards(model: IntervalModel, rewards: np.ndarray, k: int, *,
                              nature: str,
                              ctrl: str | None = None) -> NumericResult:
    """Expected reward over the first k steps (R [C<=k]), exact (k robust steps)."""
    ctrl, nature = _check_opts(model, ctrl, nature)
    op = RobustBellman(model, np.arange(model.n_choices), nature, ctrl,
                       np.asarray(rewards, float))
    x = np.zeros(model.n_states)
    for _ in range(k):
        x = op(x, "x")
    return NumericResult(x, x, x, Accuracy.EXACT, "bounded (robust)", k)


# ----------------------------------------------------------------------------- inspection
def worst_case_resolution(model: IntervalModel, values: npt.ArrayLike, *, nature: str,
                          rows: npt.ArrayLike | None = None) -> sp.csr_matrix:
    """Nature's optimal resolution against per-state ``values``: a point matrix (rows x
    states) whose row r is the distribution nature picks in row r (every row by default)."""
    rows = np.arange(model.n_choices) if rows is None else np.asarray(rows, np.int64)
    op = RobustBellman(model, rows, nature)
    return op.resolution(np.asarray(values, float))

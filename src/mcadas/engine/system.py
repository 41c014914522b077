"""The equation system on the undecided states, and the one Bellman operator.

After the graph precomputation fixes the states whose value is known, every quantitative
problem is ``x = opt_rows(A x + b)`` on the ``m`` undecided ("maybe") states: ``A`` holds
the rows (choices) of those states restricted to maybe columns, and ``b`` the known part
(probability mass into ``yes``, plus rewards).  Every iterative method and every scheduler
extraction goes through :class:`Bellman`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError
from ..models.model import LAYER_HINT
from .graph import index_dtype, nnz_rows


@dataclass(frozen=True, eq=False)
class System:
    A: sp.csr_matrix        # R' x m
    b: np.ndarray           # R'
    gs: np.ndarray          # m + 1 group starts
    states: np.ndarray      # m: original state ids
    rows: np.ndarray        # R': original row ids (or ids into a parent system)
    closed: np.ndarray      # R': all successors inside the undecided states
    offdiag: np.ndarray     # R': probability of leaving the row's own state (subtraction-free)
    leave: np.ndarray       # R': probability of going to a state outside the system

    @property
    def m(self) -> int:
        return self.A.shape[1]

    @property
    def n_rows(self) -> int:
        return self.A.shape[0]

    @property
    def deterministic(self) -> bool:
        """One row per state (a DTMC, or an MDP restricted to a policy)."""
        return self.n_rows == self.m

    @property
    def row_state(self) -> np.ndarray:
        d = self.__dict__
        if "_rs" not in d:
            object.__setattr__(self, "_rs", np.repeat(np.arange(self.m, dtype=index_dtype(
                self.m)), np.diff(self.gs)))
        return d["_rs"]

    def restrict_rows(self, keep: np.ndarray) -> System:
        """Drop rows (every state must keep at least one)."""
        counts = np.bincount(self.row_state[keep], minlength=self.m)
        if (counts == 0).any():
            raise AssertionError("restricting rows left a state without a choice")
        return System(self.A[np.flatnonzero(keep)], self.b[keep],
                      np.concatenate([[0], np.cumsum(counts)]), self.states,
                      self.rows[keep], self.closed[keep], self.offdiag[keep],
                      self.leave[keep])


def make_system(model, maybe: np.ndarray, known: np.ndarray,
                row_rewards: np.ndarray | None = None,
                allowed_rows: np.ndarray | None = None) -> System:
    """Build the system on ``maybe`` with values ``known`` on the other states.

    ``allowed_rows`` (global row mask) removes rows, e.g. rows leading to infinite reward.

    Written for the 1e7-state models: the row sums (``b``, ``leave``) are sparse
    matrix-vector products (no per-entry temporaries), index arrays are int32 below 2^31,
    and the rows are taken from the model without a copy when every row is kept.
    """
    P = model.transitions
    rs = model.row_state
    n = model.n_states
    rows_mask = maybe[rs]
    if allowed_rows is not None:
        rows_mask &= allowed_rows
    idt = index_dtype(max(P.shape[0], n) + 1)
    rows = np.flatnonzero(rows_mask).astype(idt)
    own_state = rs
    if 2 * rows.size < P.shape[0]:
        # few rows kept: copy them (the passes below then run over that copy, not over the
        # whole matrix)
        P = P[rows]
        own_state = rs[rows]
    every = rows.size == P.shape[0]
    states = np.flatnonzero(maybe).astype(idt)
    new_id = np.full(n, -1, idt)
    new_id[states] = np.arange(states.size, dtype=idt)
    # row sums over the whole matrix, then the kept rows (the same sums in the same order
    # as on a row copy): the kept rows are never copied as a matrix of their own (wlan-6:
    # 190 MB), only the entries of the system are gathered, once
    kv = np.where(maybe, 0.0, known)
    b = P @ kv                                 # probability mass into known values
    del kv
    outside = (~maybe).astype(float)
    leave = P @ outside                        # stored entries are positive, so leave > 0
    del outside                                # iff the row has an entry outside
    if not every:
        b = b[rows]
        leave = leave[rows]
    if row_rewards is not None:
        b += row_rewards[rows]
    closed = leave == 0
    nr = nnz_rows(P)
    own = own_state[nr]
    off = P.indices != own                     # entries off their own state's diagonal
    del own
    if not every:
        kept = rows_mask[nr]
        off &= kept
    row_id = nr if every else np.cumsum(rows_mask, dtype=idt)[nr] - 1
    del nr
    offdiag = np.bincount(row_id[off], weights=P.data[off], minlength=rows.size)
    del off
    col_in = maybe[P.indices]
    if not every:
        col_in &= kept
        del kept
    cnt_in = np.bincount(row_id[col_in], minlength=rows.size)
    del row_id
    indptr = np.zeros(rows.size + 1, np.int64)
    np.cumsum(cnt_in, out=indptr[1:])
    del cnt_in
    A = sp.csr_matrix((P.data[col_in], new_id[P.indices[col_in]], indptr),
                      shape=(rows.size, states.size))
    del col_in, indptr, rows_mask
    counts = np.bincount(new_id[rs[rows]], minlength=states.size)
    gs = np.zeros(states.size + 1, idt)
    np.cumsum(counts, out=gs[1:])
    out = System(A, b, gs, states, rows, closed, offdiag, leave)
    hint = getattr(model, "__dict__", {}).get(LAYER_HINT)
    if hint is not None:        # read by acyclic.acyclic_layers (checked there)
        object.__setattr__(out, "_layer_hint", hint[states])
    return out


class Bellman:
    """``q = A x + b``, reduced per state by min or max; the argopt per state.

    ``opt`` is ``"min"``, ``"max"`` or ``None`` (one row per state).
    """

    def __init__(self, system: System, opt: str | None):
        self.system = system
        self.opt = None if system.deterministic else opt
        if self.opt is None and not system.deterministic:
            raise InvalidArgumentError("an MDP system needs opt='min' or 'max'", parameter="opt")
        self._starts = system.gs[:-1]
        self._reduce = {"max": np.maximum.reduceat, "min": np.minimum.reduceat,
                        None: None}[self.opt]

    def q(self, x: np.ndarray) -> np.ndarray:
        """``A x + b`` per row (summed from ``b``, like the iteration kernel, so ``reduce(q(x))``
        equals ``self(x)`` bit for bit)."""
        return _product(self.system.A, self.system.b, x)

    def reduce(self, q: np.ndarray) -> np.ndarray:
        if self._reduce is None:
            return q
        if q.size == 0:
            return np.zeros(self.system.m)
        # Choice by choice: the first row of every state, then the j-th row of the states
        # that have one.  ``ufunc.reduceat`` costs 2-4 SpMVs on models with a few choices
        # per state; this costs one gather per choice index (the same values: min and max
        # are exact in floating point, in any order).
        first, extra = _choice_columns(self.system)
        if len(extra) > 8:       # many choices per state: reduceat is the better loop
            return self._reduce(q, self._starts)
        op = np.maximum if self.opt == "max" else np.minimum
        r = q[first]
        for states, rows in extra:
            r[states] = op(r[states], q[rows])
        return r

    def has_kernel(self) -> bool:
        """Whether the choice-major kernel of ``__call__`` is built already (a copy of the
        system's matrix: callers that apply the operator only a few times can use
        ``reduce(q(x))``, the same values, instead of building it)."""
        return f"_kernel_{self.opt}" in self.system.__dict__

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``opt_rows(A x + b)`` per state (``x``: a vector, or an ``m x k`` block whose
        columns are iterated together, reading the matrix once).  The same values as
        ``reduce(q(x))`` (min and max are exact in any order), through the choice-major
        kernel of :func:`_kernel`: one fused product with ``b`` and one contiguous min/max
        pass per choice index."""
        return _kernel(self.system, self.opt).apply(x)

    def argopt(self, q: np.ndarray, v: np.ndarray | None = None, tol: float = 0.0,
               prefer: np.ndarray | None = None) -> np.ndarray:
        """Local index of the first optimal row of each state (``q`` within ``tol`` of the
        optimum).  ``prefer`` (local indices) is kept where it is still optimal."""
        sysm = self.system
        if self.opt is None:
            return np.zeros(sysm.m, np.int64)
        if v is None:
            v = self.reduce(q)
        good = self.optimal_rows(q, v, tol)
        R = q.size
        idx = np.where(good, np.arange(R), R)
        first = np.minimum.reduceat(idx, self._starts) - self._starts
        if prefer is not None:
            pr = self._starts + prefer
            keep = good[pr]
            first = np.where(keep, prefer, first)
        return first.astype(np.int64)

    def optimal_rows(self, q: np.ndarray, v: np.ndarray, tol: float = 0.0) -> np.ndarray:
        vr = v[self.system.row_state]
        if self.opt == "max":
            return q >= vr - tol
        return q <= vr + tol


try:        # the compiled kernel behind ``A @ x``, called with a preallocated output:
    # ``y += A x`` in one pass, without scipy's per-call dispatch (~10 us, the whole step on
    # small systems) and the temporary of ``A @ x + b``
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:   # pragma: no cover - private scipy module; the public product instead
    _csr_matvec = _csr_matvecs = None


#: a choice index whose states are at least this fraction of all states gets a dense block
#: (padded rows for the states without that choice); rarer choices are gathered
_DENSE_CHOICE = 0.3


class _ChoiceMajor:
    """The system's rows rearranged for iterating ``x -> opt_rows(A x + b)``.

    Block ``j`` (``j < D``) holds the ``j``-th row of *every* state at position
    ``j * m + s``, with an empty padding row (``b = -inf`` for max, ``+inf`` for min) where
    state ``s`` has fewer choices; the rows of rarer choice indices follow, grouped by
    choice index.  One product ``y = A' x + b'`` then gives every row's value, and the
    per-state optimum is ``y[0:m]`` combined with the contiguous slices ``y[j m:(j+1) m]``
    (one elementwise min/max each) and a gather for the rare choices: no ``reduceat``
    (2-4 SpMVs on these row counts) and no per-choice gather of the common choices.
    With one row per state it is just ``y = A x + b`` fused.  Costs one copy of ``A``."""

    def __init__(self, system: System, opt: str | None):
        A, b, gs, m = system.A, system.b, system.gs, system.m
        self.m = m
        self.op = None if opt is None else (np.maximum if opt == "max" else np.minimum)
        self.tail: list[tuple[np.ndarray, slice]] = []
        if self.op is None:
            self.D = 1
            self.A, self.b = A, np.ascontiguousarray(b, dtype=float)
            return
        cnt = np.diff(gs)
        K = int(cnt.max(initial=1))
        sizes = np.bincount(cnt, minlength=K + 1)[::-1].cumsum()[::-1]  # states with >= j
        D = 1
        while D < K and sizes[D + 1] >= _DENSE_CHOICE * m:
            D += 1
        self.D = D
        slot_row = np.full(D * m, -1, np.int64)
        for j in range(D):
            st = np.flatnonzero(cnt > j)
            slot_row[j * m + st] = gs[st] + j
        parts = [slot_row]
        off = D * m
        for j in range(D, K):
            st = np.flatnonzero(cnt > j)
            parts.append(gs[st] + j)
            self.tail.append((st, slice(off, off + st.size)))
            off += st.size
        rows = np.concatenate(parts)
        valid = rows >= 0
        vr = rows[valid]
        lens = np.zeros(rows.size, np.int64)
        ln = np.diff(A.indptr)[vr]
        lens[valid] = ln
        indptr = np.concatenate([[0], np.cumsum(lens)]).astype(A.indptr.dtype)
        del lens, ln
        # the rows in slot order by scipy's compiled row gather (its data and indices are
        # the new matrix's; the padding rows are empty): no per-entry int64 positions,
        # which on wlan-6's 11.5M entries were four ~90 MB temporaries
        sub = A[vr]
        self.A = sp.csr_matrix((sub.data, sub.indices, indptr), shape=(rows.size, m))
        del sub
        pad = -np.inf if opt == "max" else np.inf
        self.b = np.full(rows.size, pad)
        self.b[valid] = b[vr]

    def apply(self, x: np.ndarray) -> np.ndarray:
        y = _product(self.A, self.b, x)
        op = self.op
        if op is None:
            return y
        m = self.m
        r = y[:m]
        if self.D == 1 and not self.tail:
            return r.copy()
        r = r.copy()
        for j in range(1, self.D):
            op(r, y[j * m:(j + 1) * m], out=r)
        for st, sl in self.tail:
            r[st] = op(r[st], y[sl])
        return r


def _product(A: sp.csr_matrix, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``b + A x`` (``x`` a vector or an ``m x k`` block; ``b`` per row), each row summed
    from its ``b`` entry in stored order."""
    x = np.ascontiguousarray(x, dtype=float)
    if x.ndim == 1:
        y = np.array(b, dtype=float)
        if _csr_matvec is not None:
            _csr_matvec(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, y)
            return y
    else:
        y = np.repeat(np.asarray(b, dtype=float)[:, None], x.shape[1], axis=1)
        if _csr_matvecs is not None:
            _csr_matvecs(A.shape[0], A.shape[1], x.shape[1], A.indptr, A.indices, A.data,
                         x.ravel(), y.ravel())
            return y
    y += A @ x       # pragma: no cover - without scipy's private kernel (other order)
    return y


def _kernel(system: System, opt: str | None) -> _ChoiceMajor:
    """The :class:`_ChoiceMajor` kernel of ``system`` under ``opt``, cached on it."""
    key = f"_kernel_{opt}"
    d = system.__dict__
    if key not in d:
        object.__setattr__(system, key, _ChoiceMajor(system, opt))
    return d[key]


def _choice_columns(system: System):
    """``(first row of each state, [(states with a j-th row, their j-th rows), ...])``,
    cached on the system."""
    d = system.__dict__
    if "_cols" not in d:
        gs = system.gs
        cnt = np.diff(gs)
        first = gs[:-1]
        extra = []
        for j in range(1, int(cnt.max(initial=1))):
            st = np.flatnonzero(cnt > j)
            extra.append((st, first[st] + j))
            if len(extra) > 8:
                break
        object.__setattr__(system, "_cols", (first, extra))
    return d["_cols"]


def system_edges(system: System) -> tuple[np.ndarray, np.ndarray]:
    """The state graph of a system as edges ``(src, dst)`` over its ``m`` states."""
    A = system.A
    return system.row_state[nnz_rows(A)], A.indices


def sub_system(system: System, idx: np.ndarray, known: np.ndarray) -> System:
    """The system restricted to the states ``idx`` (all their rows), with the values
    ``known`` of the other states folded into ``b``."""
    m = system.m
    states = np.zeros(m, bool)
    states[idx] = True
    gs = system.gs
    counts = np.diff(gs)[idx]
    rows = np.repeat(gs[idx], counts) + (np.arange(counts.sum()) -
                                         np.repeat(np.cumsum(counts) - counts, counts))
    A = system.A[rows]
    nr = nnz_rows(A)
    inside = states[A.indices]
    new_id = np.full(m, -1, np.int64)
    new_id[idx] = np.arange(idx.size)
    As = sp.csr_matrix((A.data[inside], new_id[A.indices[inside]], np.concatenate(
        [[0], np.cumsum(np.bincount(nr[inside], minlength=rows.size))])),
        shape=(rows.size, idx.size))
    out = ~inside
    b_extra = np.bincount(nr[out], weights=A.data[out] * known[A.indices[out]],
                          minlength=rows.size)
    out_mass = np.bincount(nr[out], weights=A.data[out], minlength=rows.size)
    closed = system.closed[rows] & (np.bincount(nr[out], minlength=rows.size) == 0)
    sgs = np.concatenate([[0], np.cumsum(counts)])
    return System(As, system.b[rows] + b_extra, sgs, system.states[idx], rows, closed,
                  system.offdiag[rows], system.leave[rows] + out_mass)


def full_bellman(model, opt: str | None, rewards: np.ndarray | None = None) -> Bellman:
    """The Bellman operator on the whole model (scheduler extraction and one-step
    operators use the same operator as the solvers)."""
    n = model.n_states
    return Bellman(make_system(model, np.ones(n, bool), np.zeros(n), rewards), opt)

"""The acyclic backward pass: models whose undecided part has no cycle except self-loops.

:func:`acyclic_layers` peels the graph (Kahn, :func:`mcadas.engine.graph.peel_layers`);
:func:`layer_plan` sorts the rows by the layer of their state and divides the self-loops out
subtraction-free; :func:`layered_pass` sweeps the layers bottom-up once.  The same pass
serves :func:`acyclic_solve` (one right-hand side, with optimal choices) and
:func:`mcadas.engine.reachability_probabilities_many` (an ``m x k`` block of targets).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from .graph import (_SMALL, index_dtype, longest_path_layers, nnz_rows, peel_layers,
                    structure_rank)
from ..models.model import LAYER_HINT
from .system import System, _csr_matvec

__all__ = [
    "LayerPlan",
    "acyclic_layers",
    "acyclic_solve",
    "layer_blocks",
    "layer_plan",
    "has_layer_plan",
    "layered_pass",
    "model_layer_plan",
    "with_rhs",
]


def acyclic_layers(system: System) -> np.ndarray | None:
    """Topological layers of the system's graph without self-loops, or ``None`` if it has a
    cycle of length >= 2.  Layer 0 depends only on known states; every state's successors
    lie in lower layers.

    A compiled SCC pass decides acyclicity first (cyclic systems cost no peeling).  When
    the backward pass will be the one triangular solve (one row per state, every state
    can leave), any topological order will do and the SCC ranks are returned as they are
    (one state per layer); otherwise Kahn's peeling groups the states into the fewest
    layers, since the layered pass takes a Python step per layer."""
    A = system.A
    hint = system.__dict__.get("_layer_hint")
    if hint is not None and not one_solve(system):
        layers = hinted_layers(system, hint)
        if layers is not None:
            return layers
    # the state graph on the system's own arrays: the rows of a state are contiguous
    indptr = A.indptr if system.deterministic else A.indptr[system.gs]
    rank = structure_rank(system.m, indptr, A.indices, A.data)
    if rank is None:
        return None
    if one_solve(system):
        return rank
    if system.m <= _SMALL:
        return rank        # ranked by Kahn's peeling already (graph.structure_rank)
    own = system.row_state[nnz_rows(A)]
    off = A.indices != own
    src, dst = own[off], A.indices[off]
    if system.m <= LONGEST_PATH_MAX:
        return longest_path_layers(system.m, src, dst, rank)
    del rank
    return peel_layers(system.m, src, dst)


def hinted_layers(system: System, hint: np.ndarray) -> np.ndarray | None:
    """Layers from a builder's hint (:data:`mcadas.models.model.LAYER_HINT`, one integer
    per state of the system): if it strictly decreases along every entry of ``A`` other
    than a self-loop (checked here, one comparison per entry), its distinct values
    renumbered 0, 1, ...; else ``None``.  Any such layering gives the backward pass the
    same values as Kahn's (each row's arithmetic does not depend on the layers), and it
    costs no graph search."""
    A = system.A
    if A.nnz:
        own = system.row_state[nnz_rows(A)]
        hi, hj = hint[own], hint[A.indices]
        if not ((hi > hj) | (own == A.indices)).all():
            return None
        del own, hi, hj
    h = np.asarray(hint, np.int64)
    if not h.size:
        return h
    lo = int(h.min())
    present = np.zeros(int(h.max()) - lo + 1, bool)
    present[h - lo] = True
    dense = np.cumsum(present) - 1
    return dense[h - lo]


#: systems up to this many states get their layers from one compiled Dijkstra
#: (:func:`graph.longest_path_layers`) instead of Kahn's peeling, which costs a few numpy
#: calls per layer (the larger models have large layers, where peeling is cheaper)
LONGEST_PATH_MAX = 100_000


def one_solve(system: System) -> bool:
    """Whether the acyclic pass on ``system`` is one triangular solve (no Python step per
    layer): one row per state and every state can leave."""
    return system.deterministic and bool((system.offdiag > 0).all())


@dataclass(frozen=True, eq=False)
class LayerPlan:
    """The rows of a system sorted by the layer of their state (stable), without their
    self-loop entries, which are divided out through ``den`` (the subtraction-free
    probability of leaving the row's state)."""

    m: int
    order: np.ndarray                 # sorted position -> row of the system
    A: sp.csr_matrix                  # off-diagonal part, rows in sorted order
    b: np.ndarray
    den: np.ndarray
    owner: np.ndarray                 # state of each sorted row
    bounds: tuple[tuple[int, int], ...]   # [a, b) of each non-empty layer
    gs: np.ndarray

    @property
    def n_layers(self) -> int:
        return len(self.bounds)


def layer_plan(system: System, layers: np.ndarray) -> LayerPlan:
    A = system.A
    rs = system.row_state
    row_layer = layers[rs]
    if row_layer.size and 0 <= int(row_layer.min()) and int(row_layer.max()) < 2**15:
        # the same stable order; numpy sorts 16-bit keys by radix sort, several times
        # faster than the merge sort of 64-bit ones
        row_layer = row_layer.astype(np.int16)
    order = np.argsort(row_layer, kind="stable").astype(index_dtype(A.shape[0] + 1))
    edges = np.searchsorted(row_layer[order], np.arange(int(layers.max(initial=-1)) + 2))
    del row_layer
    bounds = tuple((int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a)
    return LayerPlan(system.m, order, sorted_offdiagonal(A, rs, order), system.b[order],
                     system.offdiag[order], rs[order], bounds, system.gs)


#: entries handled per chunk when rows are rearranged (bounds the int64 temporaries)
_CHUNK = 1 << 22


def sorted_offdiagonal(A: sp.csr_matrix, row_state: np.ndarray,
                       order: np.ndarray) -> sp.csr_matrix:
    """``A[order]`` without the entries in each row's own state's column (self-loops),
    built directly in CSR: one copy of the kept entries (a masked copy and then a row
    gather made two, plus their temporaries, on the 7e6-entry systems of eajs-5)."""
    R = A.shape[0]
    nr = nnz_rows(A)
    keep = A.indices != row_state[nr]
    kept_rows = nr[keep]
    del nr
    cnt = np.bincount(kept_rows, minlength=R)
    total = int(cnt.sum())
    indptr = np.zeros(R + 1, index_dtype(total + 1))
    np.cumsum(cnt[order], out=indptr[1:])
    pos = np.empty(R, np.int64)
    pos[order] = np.arange(R)
    kept_before = np.zeros(R + 1, np.int64)
    np.cumsum(cnt, out=kept_before[1:])
    del cnt
    shift = indptr[pos].astype(np.int64)       # kept entry q of row r goes to
    shift -= kept_before[:-1]                  # shift[r] + q (q counted over all rows)
    del kept_before, pos
    indices = np.empty(total, A.indices.dtype)
    data = np.empty(total, A.data.dtype)
    q0 = 0
    for c0 in range(0, A.nnz, _CHUNK):
        kc = keep[c0:c0 + _CHUNK]
        q1 = q0 + int(np.count_nonzero(kc))
        dest = shift[kept_rows[q0:q1]]
        dest += np.arange(q0, q1)
        indices[dest] = A.indices[c0:c0 + _CHUNK][kc]
        data[dest] = A.data[c0:c0 + _CHUNK][kc]
        q0 = q1
    return sp.csr_matrix((data, indices, indptr), shape=A.shape)


def model_layer_plan(model) -> LayerPlan | None:
    """The layer plan of the whole model (every state undecided, ``b = 0``), cached on the
    model, or ``None`` when the model has a cycle other than a self-loop.  Shared by every
    query on the same model (batched reachability, conditional, lexicographic and
    multi-objective queries): each brings its own right-hand sides."""

    plan = model.__dict__.get("_acyclic_plan")
    if plan is None:
        system = whole_system(model)
        layers = acyclic_layers(system)
        plan = False if layers is None else layer_plan(system, layers)
        object.__setattr__(model, "_acyclic_plan", plan)
    return plan if isinstance(plan, LayerPlan) else None


def whole_system(model) -> System:
    """``make_system(model, every state, zeros)`` without its work: the rows of a model on
    all its states are the model's own (the matrix is shared, not copied; a layer plan
    copies what it keeps), ``b`` and ``leave`` are 0, every row is closed; only the
    probability of leaving each row's state is computed, the same way."""
    from .system import System

    P = model.transitions
    n, R = model.n_states, P.shape[0]
    idt = index_dtype(max(R, n) + 1)
    nr = nnz_rows(P)
    off = P.indices != model.row_state[nr]
    offdiag = np.bincount(nr[off], weights=P.data[off], minlength=R)
    del nr, off
    A = sp.csr_matrix((P.data, P.indices, P.indptr), shape=(R, n), copy=False)
    out = System(A, np.zeros(R), np.asarray(model.group_starts).astype(idt),
                 np.arange(n, dtype=idt), np.arange(R, dtype=idt), np.ones(R, bool), offdiag,
                 np.zeros(R))
    hint = model.__dict__.get(LAYER_HINT)
    if hint is not None:
        object.__setattr__(out, "_layer_hint", hint)
    return out


def has_layer_plan(model: Any) -> bool:
    """Whether :func:`model_layer_plan` has already built the model's layer plan (then a
    single reachability query costs one pass on it, nothing else)."""
    return isinstance(model.__dict__.get("_acyclic_plan"), LayerPlan)


def layer_blocks(plan: LayerPlan) -> list:
    """Per non-empty layer: ``(a, b, A rows, den, dead rows, starts, counts, states)`` (the
    rows ``a:b`` of the plan, the first row and the number of rows of each state, the
    states), cached on the plan: a pass only multiplies and reduces.  Plans made by
    :func:`with_rhs` share the cache."""
    d = plan.__dict__
    if "_blocks" not in d:
        out = []
        for a, b in plan.bounds:
            owners = plan.owner[a:b]
            starts = np.flatnonzero(np.concatenate([[True], owners[1:] != owners[:-1]]))
            den = plan.den[a:b]
            out.append((a, b, plan.A[a:b], den, den <= 0, starts,
                        np.diff(np.append(starts, b - a)), owners[starts]))
        object.__setattr__(plan, "_blocks", out)
    return d["_blocks"]


#: above this many choices per state a layer's min/max takes ``ufunc.reduceat``
_GATHER_MAX = 8


def _choice_columns(plan: LayerPlan) -> list:
    """Per layer block: ``[(states, rows)]`` for the 2nd, 3rd ... choice of the states that
    have one (positions in the block), or ``None`` when a state has more than
    :data:`_GATHER_MAX` choices; cached on the plan."""
    d = plan.__dict__
    if "_choice_cols" not in d:
        out: list = []
        for _a, _b, _Ab, _den, _dead, starts, counts, _states in layer_blocks(plan):
            top = int(counts.max(initial=1))
            if top > _GATHER_MAX:
                out.append(None)
                continue
            cols = []
            for j in range(1, top):
                st = np.flatnonzero(counts > j)
                cols.append((st, starts[st] + j))
            out.append(cols)
        object.__setattr__(plan, "_choice_cols", out)
    return d["_choice_cols"]


def _reduce_rows(reduce, val: np.ndarray, starts: np.ndarray, counts: np.ndarray, cols):
    """``reduce.reduceat(val, starts, axis=0)`` (rows of a state are consecutive): for few
    choices per state the first row of every state, then the j-th row of the states that
    have one (one gather per choice index; ``reduceat`` along the rows of a 2-D block is
    one inner loop per state).  The same values in the same order: min/max are exact."""
    if cols is None:
        return reduce.reduceat(val, starts, axis=0)
    red = val[starts]
    for st, rows in cols:
        red[st] = reduce(red[st], val[rows])
    return red


def with_rhs(plan: LayerPlan, b: np.ndarray) -> LayerPlan:
    """``plan`` with the right-hand sides ``b`` (rows in the plan's order), sharing its cached
    layer blocks."""
    new = replace(plan, b=b)
    for key in ("_blocks", "_choice_cols"):
        if key in plan.__dict__:
            object.__setattr__(new, key, plan.__dict__[key])
    return new


def layered_pass(plan: LayerPlan, opt: str | None, *, k: int | None = None,
                 use_b: bool = True, targets: np.ndarray | None = None,
                 dead_rows: str = "exclude", choices: bool = False, lead: bool = False):
    """One backward sweep over the layers of ``plan``.

    Solves ``x = opt(A x + b)`` (``k=None``: one vector) or, with ``k`` columns, the same
    operator on an ``m x k`` block; ``targets`` (``m x k`` boolean) fixes those entries to 1
    as they are reached (a reachability target per column).  Rows that only loop on their
    state (``den = 0``) are excluded from min/max (``dead_rows="exclude"``; a state with
    only such rows gets 0) or count as 0 (``"zero"``: staying forever never reaches a
    target).  With ``choices`` also returns the local first optimal row per state.

    ``lead`` (with ``k`` columns and ``opt``): only column 0 is optimised; the other columns
    take the values of the row chosen for column 0, i.e. they evaluate other right-hand
    sides under the optimal choices, in the same sweep (``plan.b`` may then be ``R x k``).
    """
    m = plan.m
    if k is None and targets is None and not lead and plan.b.ndim == 1 and \
            _csr_matvec is not None:
        return _vector_pass(plan, opt, use_b, dead_rows, choices)
    x = np.zeros(m) if k is None else np.zeros((m, k))
    choice = np.zeros(m, np.int64) if choices else None
    reduce = None if opt is None else (np.maximum if opt == "max" else np.minimum)
    bad = -np.inf if opt == "max" else np.inf
    extra = _choice_columns(plan) if reduce is not None else []
    for i, blk in enumerate(layer_blocks(plan)):
        a, b, Ab, den, dead, starts, counts, states = blk
        # the same operations as (A x + b) / den, in place on the product
        val = Ab @ x
        if plan.b.ndim == 2:
            val += plan.b[a:b]
        elif use_b:
            val += plan.b[a:b] if k is None else plan.b[a:b, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            val /= den if k is None else den[:, None]
        if lead and reduce is not None:
            score = np.where(dead, bad, val[:, 0])
            red0 = reduce.reduceat(score, starts)
            hit = score == np.repeat(red0, counts)
            idx = np.where(hit, np.arange(b - a), b - a)
            first = np.minimum(np.minimum.reduceat(idx, starts), b - a - 1)
            red = val[first]
            red[np.isinf(red0)] = 0.0
            x[states] = red
            if choice is not None:
                choice[states] = plan.order[a + first] - plan.gs[states]
            continue
        if reduce is None:
            if dead.any():
                val = np.where(dead if k is None else dead[:, None], 0.0, val)
            red = val[starts]
        elif dead_rows == "zero":
            if dead.any():
                val[dead] = 0.0
            red = _reduce_rows(reduce, val, starts, counts, extra[i])
        else:
            val = np.where(dead if k is None else dead[:, None], bad, val)
            red = _reduce_rows(reduce, val, starts, counts, extra[i])
            red = np.where(np.isinf(red) & (red == bad), 0.0, red)
        if targets is not None:     # (red is a new array: val[starts] or a reduction)
            np.copyto(red, 1.0, where=targets[states])
        x[states] = red
        if choice is not None and reduce is not None:
            hit = (val == np.repeat(red, counts))
            idx = np.where(hit, np.arange(b - a), b - a)
            first = np.minimum.reduceat(idx, starts)
            glob_rows = plan.order[a + np.minimum(first, b - a - 1)]
            choice[states] = glob_rows - plan.gs[states]
    return (x, choice) if choices else x


def _vector_blocks(plan: LayerPlan) -> list:
    """Per non-empty layer, what :func:`_vector_pass` needs, as raw slices of the plan's
    arrays (no sparse matrix per layer: scipy's slicing and product dispatch cost ~0.1 ms
    per layer, the whole step on the thin layers of csma or brp): ``(a, b, indptr of the
    layer rebased to 0, first and last entry, local first row of each state or None when
    every state has one row, the states, whether a row only loops)``.  Cached on the
    plan."""
    d = plan.__dict__
    if "_vblocks" not in d:
        indptr = plan.A.indptr
        owner = plan.owner
        first = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]])) \
            if owner.size else np.zeros(0, np.int64)
        a_s = np.array([a for a, _ in plan.bounds], np.int64)
        b_s = np.array([b for _, b in plan.bounds], np.int64)
        lo, hi = np.searchsorted(first, a_s), np.searchsorted(first, b_s)
        dead = plan.den <= 0
        dead_layer = np.add.reduceat(dead, a_s) > 0 if a_s.size else np.zeros(0, bool)
        out = []
        for j, (a, b) in enumerate(plan.bounds):
            fs = first[lo[j]:hi[j]]
            single = fs.size == b - a
            ia = int(indptr[a])
            out.append((a, b, indptr[a:b + 1] - ia, ia, int(indptr[b]),
                        None if single else fs - a, owner[fs], bool(dead_layer[j])))
        object.__setattr__(plan, "_vblocks", out)
    return d["_vblocks"]


def _vector_pass(plan: LayerPlan, opt: str | None, use_b: bool, dead_rows: str,
                 choices: bool):
    """:func:`layered_pass` for one right-hand side: per layer one compiled product
    ``y = b + A x`` into a fresh vector, the division by ``den``, and the per-state min/max
    only where a state has several rows."""
    m = plan.m
    A = plan.A
    ind, dat = A.indices, A.data
    x = np.zeros(m)
    choice = np.zeros(m, np.int64) if choices else None
    reduce = None if opt is None else (np.maximum if opt == "max" else np.minimum)
    bad = -np.inf if opt == "max" else np.inf
    pb = plan.b
    with np.errstate(divide="ignore", invalid="ignore"):
        for a, b, ptr, ia, ib, starts, states, has_dead in _vector_blocks(plan):
            val = pb[a:b].copy() if use_b else np.zeros(b - a)
            assert _csr_matvec is not None
            _csr_matvec(b - a, m, ptr, ind[ia:ib], dat[ia:ib], x, val)
            val /= plan.den[a:b]
            if has_dead:
                dead = plan.den[a:b] <= 0
                val[dead] = 0.0 if (reduce is None or dead_rows == "zero") else bad
            if starts is None or reduce is None:
                red = val if starts is None else val[starts]
                if has_dead and reduce is not None and dead_rows != "zero":
                    red = np.where(red == bad, 0.0, red)
                x[states] = red
                continue
            red = reduce.reduceat(val, starts)
            if has_dead and dead_rows != "zero":
                red = np.where(np.isinf(red) & (red == bad), 0.0, red)
            x[states] = red
            if choice is not None:
                counts = np.diff(np.append(starts, b - a))
                hit = val == np.repeat(red, counts)
                idx = np.where(hit, np.arange(b - a), b - a)
                fr = np.minimum.reduceat(idx, starts)
                choice[states] = plan.order[a + np.minimum(fr, b - a - 1)] - plan.gs[states]
    return (x, choice) if choices else x


#: smaller one-row-per-state systems take the layer sweep (a few steps; no
#: scipy.sparse.linalg import, ~60 ms of a small check) instead of the triangular solve
TRIANGULAR_MIN = 200


def acyclic_solve(system: System, opt, layer: np.ndarray):
    """One backward pass over the layers; self-loops are divided out subtraction-free.

    Exact up to floating-point rounding.  Returns ``(x, choice)`` with the local optimal
    choice per state (rows that only loop on their state are never chosen).
    """
    m = system.m
    if one_solve(system) and m > TRIANGULAR_MIN:
        return _acyclic_triangular(system, layer), np.zeros(m, np.int64)
    plan = layer_plan(system, layer)
    if opt is None or system.deterministic:
        return layered_pass(plan, None), np.zeros(m, np.int64)
    return layered_pass(plan, opt, choices=True)


def _acyclic_triangular(system: System, layer):
    """The acyclic pass for one row per state as one compiled triangular solve: in
    topological order ``(D - A_off) x = b`` is lower triangular, and forward substitution
    performs the subtraction-free divisions of the layer sweep, without a Python step per
    layer (chains with thousands of layers).

    The rows are scaled by ``1 / D`` here (``x_i = b_i / D_i + sum_j (A_ij / D_i) x_j``,
    still subtraction-free), so the matrix handed to SuperLU has a unit diagonal and is
    built once, directly in CSR (no COO triplets), and solved in place: on the 4.7M-state
    nand model this pass needed about 3x the system's size in temporaries before."""
    m = system.m
    A = system.A
    idt = index_dtype(m + 1)
    nr = nnz_rows(A)
    off = A.indices != nr
    rows_of_kept = nr[off]
    del nr
    cnt = np.bincount(rows_of_kept, minlength=m)
    order = np.argsort(layer, kind="stable").astype(idt)
    pos = np.empty(m, idt)
    pos[order] = np.arange(m, dtype=idt)
    # entries per row without the self-loop; the row's diagonal goes last (it is the
    # largest column of a lower-triangular row)
    length = cnt[order] + 1
    indptr = np.zeros(m + 1, index_dtype(int(length.sum()) + 1))
    np.cumsum(length, out=indptr[1:])
    del length
    # where each kept entry goes: its new row's start + its rank among the row's kept
    # entries (= its position among all kept entries - the kept entries of earlier rows)
    kept_before = np.zeros(m + 1, np.int64)
    np.cumsum(cnt, out=kept_before[1:])
    del cnt
    shift = indptr[pos].astype(np.int64)
    shift -= kept_before[:-1]
    del kept_before
    inv_d = 1.0 / system.offdiag
    total = int(indptr[-1])
    indices = np.empty(total, idt)
    data = np.empty(total, float)
    dest = shift[rows_of_kept]
    dest += np.arange(dest.size)
    del shift
    indices[dest] = pos[A.indices[off]]
    vals = A.data[off]
    vals *= inv_d[rows_of_kept]
    np.negative(vals, out=vals)
    data[dest] = vals
    del vals, dest, rows_of_kept, off
    diag = indptr[1:] - 1
    indices[diag] = np.arange(m, dtype=idt)
    data[diag] = 1.0
    del diag
    M = sp.csr_matrix((data, indices, indptr), shape=(m, m))
    del data, indices, indptr
    rhs = system.b[order]
    rhs *= inv_d[order]
    del inv_d, order
    import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up
    y = spla.spsolve_triangular(M, rhs, lower=True, overwrite_A=True, overwrite_b=True,
                                unit_diagonal=True)
    return y[pos]

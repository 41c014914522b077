"""Topological solving: the undecided states SCC by SCC, bottom-up.

The SCCs of one topological layer of the condensation are independent, so they are solved
together as one system whose ``b`` already holds the values of the lower layers.  Lower and
upper bounds are carried separately through the layers, so the result stays sound.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .env import weakest
from .graph import gather_rows, nnz_rows
from .system import System


def _layers(system: System):
    m = system.m
    A = system.A
    nr = nnz_rows(A)
    src = system.row_state[nr]
    G = sp.csr_matrix((np.ones(A.nnz), (src, A.indices)), shape=(m, m))
    ncomp, lab = connected_components(G, directed=True, connection="strong")
    cs, ct = lab[src], lab[A.indices]
    cross = cs != ct
    C = sp.csr_matrix((np.ones(int(cross.sum())), (cs[cross], ct[cross])),
                      shape=(ncomp, ncomp))
    C.sum_duplicates()
    C.data[:] = 1.0
    outdeg = np.diff(C.indptr).astype(np.int64)
    CT = C.T.tocsr()
    clayer = np.full(ncomp, -1, np.int64)
    frontier = np.flatnonzero(outdeg == 0)
    L = 0
    while frontier.size:
        clayer[frontier] = L
        preds, k = np.unique(gather_rows(CT, frontier)[0], return_counts=True)
        outdeg[preds] -= k
        frontier = preds[(outdeg[preds] == 0) & (clayer[preds] == -1)]
        L += 1
    return clayer[lab], L


def _sub(system: System, idx: np.ndarray, known: np.ndarray, solved_mask) -> System:
    """System restricted to the states ``idx``, with the values ``known`` of the already
    solved states folded into ``b``."""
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


def topological_solve(system: System, opt, env, *, kind, collapse, collapse_rows):
    from .reach import _Outcome, solve_system

    layer, nl = _layers(system)
    m = system.m
    x = np.zeros(m)
    lo = np.zeros(m)
    up = np.zeros(m)
    inner = env.with_(method="auto")
    acc = "exact"
    iters = 0
    order = np.argsort(layer, kind="stable")
    bounds = np.searchsorted(layer[order], np.arange(nl + 1))
    for L in range(nl):
        idx = order[bounds[L]:bounds[L + 1]]
        subs = [_sub(system, idx, x, None)]
        same = np.array_equal(lo, x) and np.array_equal(up, x)
        if not same:
            subs += [_sub(system, idx, lo, None), _sub(system, idx, up, None)]
        outs = []
        for s in subs:
            cr = None if collapse_rows is None else collapse_rows[s.rows]
            outs.append(solve_system(s, opt, inner, kind=kind, collapse=collapse,
                                     collapse_rows=cr))
        o = outs[0]
        x[idx] = o.x
        if same:
            lo[idx], up[idx] = o.l, o.u
        else:
            lo[idx], up[idx] = outs[1].l, outs[2].u
        acc = weakest(acc, *(oo.accuracy for oo in outs))
        iters += sum(oo.iterations for oo in outs)
    return _Outcome(x, np.minimum(lo, x), np.maximum(up, x), acc, "topological", iters)


def blockwise(system: System, opt, x0, env):
    """Block Gauss-Seidel for MDPs: plain value iteration inside each topological layer of
    SCCs, bottom-up, so every layer starts from converged downstream values."""
    from .solvers import value_iteration

    layer, nl = _layers(system)
    x = x0.astype(float, copy=True)
    order = np.argsort(layer, kind="stable")
    bounds = np.searchsorted(layer[order], np.arange(nl + 1))
    total = 0
    for L in range(nl):
        idx = order[bounds[L]:bounds[L + 1]]
        sub = _sub(system, idx, x, None)
        xs, it = value_iteration(sub, opt, x[idx], env)
        x[idx] = xs
        total += it
    return x, total

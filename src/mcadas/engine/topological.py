"""Topological solving: the undecided states SCC by SCC, bottom-up.

The SCCs of one topological layer of the condensation are independent, so they are solved
together as one system whose ``b`` already holds the values of the lower layers.  Lower and
upper bounds are carried separately through the layers, so the result stays sound.

Each layer is solved by the ``solve`` callback (the dispatcher's ``solve_system`` with
method ``auto``), so this module does not import the dispatcher.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .graph import condensation_layers
from .result import Accuracy, NumericResult, weakest
from .system import System, sub_system, system_edges

__all__ = ["topological_solve"]


def topological_solve(system: System, opt, env, *, kind: str, collapse: bool,
                      collapse_rows: np.ndarray | None,
                      solve: Callable[..., NumericResult]) -> NumericResult:
    layer, nl = condensation_layers(system.m, *system_edges(system))
    m = system.m
    x = np.zeros(m)
    lo = np.zeros(m)
    up = np.zeros(m)
    inner = env.with_(method="auto")
    acc = Accuracy.EXACT
    iters = 0
    order = np.argsort(layer, kind="stable")
    bounds = np.searchsorted(layer[order], np.arange(nl + 1))
    for L in range(nl):
        idx = order[bounds[L]:bounds[L + 1]]
        subs = [sub_system(system, idx, x)]
        same = np.array_equal(lo, x) and np.array_equal(up, x)
        if not same:
            subs += [sub_system(system, idx, lo), sub_system(system, idx, up)]
        outs = []
        for s in subs:
            cr = None if collapse_rows is None else collapse_rows[s.rows]
            outs.append(solve(s, opt, inner, kind=kind, collapse=collapse, collapse_rows=cr))
        o = outs[0]
        x[idx] = o.values
        if same:
            lo[idx], up[idx] = o.lower, o.upper
        else:
            lo[idx], up[idx] = outs[1].lower, outs[2].upper
        acc = weakest(acc, *(oo.accuracy for oo in outs))
        iters += sum(oo.iterations for oo in outs)
    return NumericResult(x, np.minimum(lo, x), np.maximum(up, x), acc, "topological", iters)

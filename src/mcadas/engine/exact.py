"""Exact rational values for the few states whose comparison with a threshold floating
point cannot decide.

A probability given as a double is taken to stand for the shortest decimal that reads back
as that double (``Fraction(repr(p))``): the decimal a model file holds whenever it has at
most 15 significant digits, and the one a shortest-round-trip printer (mcadas, Storm,
PRISM) writes otherwise.  Rows the model normalised when it was built are read from the
given values and normalised exactly.  On those rationals

* ``P(X psi)`` is a sum over the successors (per row, then min/max on an MDP);
* ``P(phi U psi)`` on a DTMC is the solution of a small linear system over the states the
  queried ones can reach inside the undecided part, solved by Gaussian elimination in
  :class:`fractions.Fraction` (when that part has at most ``limit`` states).

Everything else returns ``None``: the caller then reports the comparison as undecided.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from . import graph

__all__ = ["exact_probability", "exact_row", "exact_next", "exact_until", "EXACT_LIMIT"]

#: largest undecided sub-problem solved in rational arithmetic
EXACT_LIMIT = 120


def exact_probability(p: float) -> Fraction:
    """The rational a stored probability stands for: its shortest round-trip decimal."""
    return Fraction(repr(float(p)))


def exact_row(model, r: int) -> list[tuple[int, Fraction]]:
    """The successors of row ``r`` with their exact probabilities.  A row the model
    normalised when it was built (its given values did not sum to 1 in floating point) is
    normalised here exactly, from the given values."""
    P = model.transitions
    a, b = int(P.indptr[r]), int(P.indptr[r + 1])
    vals = P.data[a:b]
    given = model.__dict__.get("_given_probabilities")
    if given is not None:
        pos, raw = given
        i = int(np.searchsorted(pos, a))
        if i < pos.size and pos[i] == a:
            vals = raw[i:i + (b - a)]
            q = [exact_probability(v) for v in vals]
            total = sum(q, Fraction(0))
            return [(int(t), x / total) for t, x in zip(P.indices[a:b], q)]
    return [(int(t), exact_probability(v)) for t, v in zip(P.indices[a:b], vals)]


def _row_sums(model, rows: np.ndarray, psi: np.ndarray) -> list[Fraction]:
    return [sum((x for t, x in exact_row(model, int(r)) if psi[t]), Fraction(0))
            for r in rows]


def exact_next(model, psi: np.ndarray, states: np.ndarray, opt: str | None = None
               ) -> list[Fraction]:
    """Exact ``P(X psi)`` (min/max over the rows on an MDP) at ``states``."""
    gs = model.group_starts
    out = []
    for s in np.asarray(states, np.int64):
        vals = _row_sums(model, np.arange(gs[s], gs[s + 1]), psi)
        out.append(vals[0] if opt is None or len(vals) == 1 else
                   (max(vals) if opt == "max" else min(vals)))
    return out


def _closure(model, maybe: np.ndarray, states: np.ndarray, limit: int) -> list[int] | None:
    """Undecided states reachable from ``states`` through undecided states (any row), or
    None when there are more than ``limit``."""
    P = model.transitions
    gs = model.group_starts
    seen = np.zeros(model.n_states, bool)
    frontier = [int(s) for s in states if maybe[s]]
    seen[frontier] = True
    order = list(frontier)
    while frontier:
        nxt = []
        for s in frontier:
            a, b = P.indptr[gs[s]], P.indptr[gs[s + 1]]
            for t in P.indices[a:b]:
                if maybe[t] and not seen[t]:
                    seen[t] = True
                    nxt.append(int(t))
                    order.append(int(t))
                    if len(order) > limit:
                        return None
        frontier = nxt
    return order


def _solve(model, order: list[int], rows: dict[int, int], yes: np.ndarray
           ) -> dict[int, Fraction] | None:
    """Exact values of the chain that plays row ``rows[s]`` in each state of ``order`` (the
    other successors known: 1 in ``yes``, else 0): dense rational Gauss-Jordan elimination
    of ``(I - A) x = b``.  None if the system is singular (the chain can stay forever)."""
    idx = {s: i for i, s in enumerate(order)}
    m = len(order)
    M = [[Fraction(0)] * (m + 1) for _ in range(m)]
    for s, i in idx.items():
        M[i][i] += 1
        for t, q in exact_row(model, rows[s]):
            if yes[t]:
                M[i][m] += q
            elif t in idx:
                M[i][idx[t]] -= q
    for c in range(m):
        piv = next((r for r in range(c, m) if M[r][c] != 0), None)
        if piv is None:
            return None
        M[c], M[piv] = M[piv], M[c]
        inv = 1 / M[c][c]
        M[c] = [v * inv for v in M[c]]
        for r in range(m):
            if r != c and M[r][c] != 0:
                f = M[r][c]
                M[r] = [a - f * b for a, b in zip(M[r], M[c])]
    return {s: M[i][m] for s, i in idx.items()}


def exact_until(model, phi: np.ndarray, psi: np.ndarray, states: np.ndarray, *,
                opt: str | None = None, values: np.ndarray | None = None,
                limit: int = EXACT_LIMIT, rounds: int = 20) -> list[Fraction] | None:
    """Exact ``P(phi U psi)`` at ``states`` (Pmin/Pmax on an MDP), or None when more than
    ``limit`` undecided states are reachable from them, or an MDP's optimum is not found.

    On an MDP, policy iteration in rational arithmetic starts from the rows that are optimal
    for the floating-point ``values`` and stops when no row improves strictly: the value of
    a policy that satisfies the Bellman optimality equations is the optimum (Pmin: the
    fixpoint is unique after Prob0E; Pmax: a policy's value is at most Pmax, a fixpoint at
    least the least fixpoint Pmax)."""
    states = np.asarray(states, np.int64)
    if not model.is_mdp:
        no = graph.prob0(model, phi, psi)
        yes = graph.prob1(model, phi, psi, no)
    elif opt == "min":
        no = graph.prob0e(model, phi, psi)
        yes = graph.prob1a(model, phi, psi, no)
    elif opt == "max":
        no = graph.prob0a(model, phi, psi)
        yes = graph.prob1e(model, phi, psi, no)
    else:
        return None
    maybe = ~(yes | no)
    order = _closure(model, maybe, states, limit)
    if order is None:
        return None
    gs = model.group_starts
    known = np.where(yes, 1.0, 0.0)
    if values is not None:
        known = np.where(maybe, values, known)
    P = model.transitions
    rows: dict[int, int] = {}
    for s in order:
        r0, r1 = int(gs[s]), int(gs[s + 1])
        q = [float(P.data[P.indptr[r]:P.indptr[r + 1]] @ known[P.indices[P.indptr[r]:
                                                                       P.indptr[r + 1]]])
             for r in range(r0, r1)]
        best = max(q) if opt == "max" else min(q)
        # among the (nearly) optimal rows prefer one that leaves the state
        cands = [r for r, v in zip(range(r0, r1), q) if abs(v - best) <= 1e-9]
        leaving = [r for r in cands if any(t != s for t, _ in exact_row(model, r))]
        rows[s] = (leaving or cands)[0]
    for _ in range(rounds):
        x = _solve(model, order, rows, yes)
        if x is None:
            return None

        def val(t: int) -> Fraction:
            return Fraction(1) if yes[t] else x.get(t, Fraction(0))

        changed = False
        for s in order:
            cur = x[s]
            for r in range(int(gs[s]), int(gs[s + 1])):
                v = sum((q * val(t) for t, q in exact_row(model, r)), Fraction(0))
                if (v > cur) if opt == "max" else (v < cur) if opt == "min" else False:
                    rows[s], cur, changed = r, v, True
        if not changed:
            return [Fraction(1) if yes[s] else Fraction(0) if no[s] else x[int(s)]
                    for s in states]
    return None

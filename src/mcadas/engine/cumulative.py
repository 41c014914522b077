"""Cumulative rewards over a long horizon (``R [C<=k]`` with k in the millions), soundly.

``x_t = Phi^t(0)`` is the expected reward of the first ``t`` steps (``Phi`` the Bellman
operator of the rewards on the whole model).  Stepping ``k`` times costs ``k`` Python-level
steps; for ``k = 10^6`` that is 10-30 s even on a 100-state model.  With nonnegative rewards
the iterates grow (``x_0 = 0 <= x_1`` and ``Phi`` is monotone), so after ``T`` steps

* ``x_T <= x_k``, and ``x_k <= x_inf``, the total reward ``R [C]`` (where finite; computed
  once by the sound engine, its certified upper bound is used);
* for a window of ``p`` steps with increment ``D = x_T - x_{T-p}``: any ``G >= D`` with
  ``max_a P_a G <= G`` (superharmonic over every row) bounds the growth of every later
  window, so ``x_{T+jp} <= x_T + j G``; any ``g <= D`` with ``min_a P_a g >= g`` gives
  ``x_{T+jp} >= x_T + j g``.  For an MDP the side the optimiser controls (upper for Rmin,
  lower for Rmax) uses the greedy policy ``sigma`` at ``x_T`` instead:
  ``x_{T+n} <= / >= Phi_sigma^n(x_T)``, with ``D`` the policy's own ``p``-step increment
  and the (super/sub)harmonic condition for ``P_sigma`` only.  ``p`` in 1..4 covers
  periodic chains (a gridworld alternates between two classes of cells).

The gain vectors are found without solving anything: the maximum (minimum) of ``D`` over
the states reachable from each state is exactly superharmonic (subharmonic: the rows are
stochastic), and ``G <- max(D, max_a P_a G)`` (``g <- min(D, min_a P_a g)``) keeps that
property while tightening it on transient states; the final vector is checked with the
rounding allowance of :func:`mcadas.engine.solvers.certify`.

Checkpoints come at doubling step counts; the iteration stops as soon as the bounds meet
the precision (``bounded``, or ``exact`` if they coincide, e.g. a fixpoint reached exactly
or a constant gain); otherwise it steps on to ``k`` (``exact``, as before).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..errors import McadasError
from .env import SolverEnv
from .graph import edge_sccs, peel_layers
from .result import Accuracy, NumericResult
from .solvers import UNIT_ROUNDOFF, _converged
from .system import Bellman, System, system_edges

__all__ = ["long_horizon_cumulative", "FIRST_CHECK", "PERIODS"]

#: the first checkpoint (step count); later ones at doubling counts
FIRST_CHECK = 64
#: window lengths tried at a checkpoint (periodic chains); checkpoints fall on steps
#: ``T`` with ``k - T`` a multiple of every one of them
PERIODS = (1, 2, 3, 4)
_LCM = 12


def long_horizon_cumulative(system: System, opt: str | None, k: int, env: SolverEnv,
                            total_upper=None) -> NumericResult:
    """``Phi^k(0)`` on a system covering the whole model (nonnegative rewards in ``b``),
    stopped early with certified bounds where they meet ``env``'s precision.

    ``total_upper`` is a callable returning an upper bound of the total reward per state
    (``inf`` where it is infinite) or ``None``; it is called at most once, and only when
    the growth bounds alone have not met the precision at a checkpoint."""
    bell = Bellman(system, opt)
    hist: deque[np.ndarray] = deque(maxlen=2 * max(PERIODS) + 1)
    x = np.zeros(system.m)
    hist.append(x)
    graph = _Reach(system)
    inf_upper = None
    asked_total = False
    next_check = FIRST_CHECK
    t = 0
    while t < k:
        y = bell(x)
        t += 1
        if np.array_equal(y, x):
            # a fixpoint, reached exactly: every later step gives the same vector
            return NumericResult(y, y, y, Accuracy.EXACT, "bounded (fixpoint)", t,
                                 notes=(f"the iterates were stationary after {t} of "
                                        f"{k} steps",))
        x = y
        hist.append(x)
        if t < next_check or (k - t) % _LCM or t == k:
            continue
        next_check = 2 * t
        lo, up = _bounds(system, bell, opt, hist, k - t, graph)
        if not _converged(lo, up, env.precision, env.relative) and not asked_total and \
                total_upper is not None and k - t > 4 * t:
            asked_total = True
            inf_upper = total_upper()
        if inf_upper is not None:
            up = np.minimum(up, inf_upper)
        if _converged(lo, up, env.precision, env.relative):
            exact = bool(np.array_equal(lo, up))
            values = lo if exact else lo + 0.5 * (up - lo)
            return NumericResult(values, lo, up, Accuracy.EXACT if exact else Accuracy.BOUNDED,
                                 "bounded (extrapolated)", t,
                                 notes=(f"stepped {t} of {k} steps; the remaining "
                                        f"{k - t} bounded by certified growth rates",))
    return NumericResult(x, x, x, Accuracy.EXACT, "bounded", t)


def _bounds(system, bell, opt, hist, rest, graph):
    """Certified ``(lower, upper)`` of ``x_k`` from the last iterates (``rest = k - T``
    steps to go, a multiple of every window length): the best window."""
    x = hist[-1]
    best = None
    sigma: System | None = None
    sbell: Bellman | None = None
    sgraph: _Reach | None = None
    for p in PERIODS:
        if len(hist) <= p:
            break
        D = x - hist[-1 - p]
        j = rest // p
        lo, up = x.copy(), np.full(x.size, np.inf)
        if system.deterministic:
            G = _majorant(system, bell, D, graph)
            g = _minorant(system, bell, D, graph)
        else:
            if sigma is None:
                sigma = _greedy_system(system, bell, x)
                sbell = Bellman(sigma, None)
                sgraph = _Reach(sigma)
            e = _policy_increment(sbell, x, p)
            if opt == "max":
                G = _majorant(system, bell, D, graph)
                g = _minorant(sigma, sbell, e, sgraph)
            else:
                G = _majorant(sigma, sbell, e, sgraph)
                g = _minorant(system, bell, D, graph)
        if G is not None:
            up = x + j * G
        if g is not None:
            lo = np.maximum(x, x + j * g)
        gap = float(np.max(up - lo))
        if best is None or gap < best[0]:
            best = (gap, lo, up)
        if gap == 0.0:
            break
    assert best is not None
    return best[1], best[2]


def _greedy_system(system: System, bell: Bellman, x: np.ndarray) -> System:
    """The system restricted to the first optimal row of each state at ``x``."""
    q = bell.q(x)
    choice = bell.argopt(q, bell.reduce(q))
    keep = np.zeros(system.n_rows, bool)
    keep[system.gs[:-1] + choice] = True
    return system.restrict_rows(keep)


def _policy_increment(sbell: Bellman, x: np.ndarray, p: int) -> np.ndarray:
    """``Phi_sigma^p(x) - x``: nonnegative, also in floating point, when ``sigma`` is greedy
    at ``x`` (its first step computes exactly the rows ``Phi`` chose) and the iterates
    grow (every operation is monotone)."""
    y = x
    for _ in range(p):
        y = sbell(y)
    return y - x


class _Reach:
    """The SCC condensation of a system's graph, for maxima/minima over reachable sets."""

    def __init__(self, system: System):
        src, dst = system_edges(system)
        self.m = system.m
        ncomp, lab = edge_sccs(system.m, src, dst)
        self.ncomp, self.lab = ncomp, lab
        cs, ct = lab[src], lab[dst]
        cross = cs != ct
        cs, ct = cs[cross], ct[cross]
        layer = peel_layers(ncomp, cs, ct)       # 0: no edge leaves the component
        order = np.argsort(layer[cs], kind="stable")
        self.cs, self.ct = cs[order], ct[order]
        lay = layer[self.cs]
        self.bounds = np.searchsorted(lay, np.arange(int(layer.max(initial=0)) + 2))

    def extreme(self, v: np.ndarray, op) -> np.ndarray:
        """``op`` (np.maximum or np.minimum) of ``v`` over the states reachable from each
        state (itself included)."""
        init = -np.inf if op is np.maximum else np.inf
        c = np.full(self.ncomp, init)
        op.at(c, self.lab, v)
        b = self.bounds
        for L in range(1, b.size - 1):          # components whose successors are done
            a, z = int(b[L]), int(b[L + 1])
            if z > a:
                op.at(c, self.cs[a:z], c[self.ct[a:z]])
        return c[self.lab]


def _slack(system: System, v: np.ndarray) -> np.ndarray:
    """The rounding allowance of computing ``A v`` row by row, per state (as in
    :func:`mcadas.engine.solvers.certify`)."""
    A = system.A
    kk = int(np.diff(A.indptr).max(initial=1)) + 2
    row = (kk + 1) * UNIT_ROUNDOFF * (abs(A) @ np.abs(v))
    return np.maximum.reduceat(row, system.gs[:-1]) if row.size else row


def _harmonic_step(system: System, bell: Bellman, v: np.ndarray, op) -> np.ndarray:
    """``op`` over the rows of each state of ``A v`` (no rewards)."""
    q = system.A @ v
    if system.deterministic:
        return q
    red = np.maximum.reduceat if op is np.maximum else np.minimum.reduceat
    return red(q, system.gs[:-1])


def _majorant(system, bell, D, graph, iterations=64):
    """A vector ``G >= D`` with ``max_a P_a G <= G`` (up to rounding), or None."""
    G = graph.extreme(D, np.maximum)
    for _ in range(iterations):
        H = np.maximum(D, _harmonic_step(system, bell, G, np.maximum))
        H = np.minimum(H, G)                    # never above the previous majorant
        if np.array_equal(H, G):
            break
        G = H
    if (_harmonic_step(system, bell, G, np.maximum) <= G + _slack(system, G)).all():
        return G
    return None                                  # pragma: no cover - rounding only


def _minorant(system, bell, D, graph, iterations=64):
    """A vector ``0 <= g <= D`` with ``min_a P_a g >= g`` (up to rounding), or None."""
    g = np.maximum(graph.extreme(D, np.minimum), 0.0)
    for _ in range(iterations):
        h = np.minimum(D, _harmonic_step(system, bell, g, np.minimum))
        h = np.maximum(h, g)
        if np.array_equal(h, g):
            break
        g = h
    if (_harmonic_step(system, bell, g, np.minimum) >= g - _slack(system, g)).all():
        return g
    return None                                  # pragma: no cover - rounding only


def safe_total_upper(fn, states: np.ndarray | None = None):
    """Wrap the total-reward computation: its upper bound (on ``states`` only, a mask,
    when given), or None when it fails."""
    def run():
        try:
            r = fn()
        except (McadasError, ArithmeticError):
            return None
        up = np.asarray(r.upper, float)
        return up if states is None else up[states]
    return run

"""The human-vehicle Markov chain M_h (SPEC.md section 5), built natively and vectorised.

The reachable state space is explored breadth-first, one *frontier* (the states discovered
in the previous layer) at a time.  The successors of the whole frontier are computed with
numpy masks, one mask per case of the specification (D1-D4 for the decision-making step,
C1-C4 for the control step); every state is encoded as one int64 key, keys are deduplicated
with :func:`numpy.unique` and mapped to state ids with :func:`numpy.searchsorted` on a sorted
array of the keys seen so far.  There is no Python loop over states or transitions; the only
loop is over BFS layers (a few dozen: the model is layered by time).

The same explorer builds the ADAS MDP of :mod:`mcadas.adas.assist`; the rules that differ
are switched by :class:`_Rules`.

>>> from mcadas.adas.driver import build_human_dtmc
>>> from mcadas.adas.scenario import Scenario
>>> from mcadas.adas.tables import Tables
>>> tables = Tables.constant(crash=0.1)
>>> m = build_human_dtmc(Scenario("average", 25, 15, 50), tables)
>>> m.valuations.names
('t', 'crashed', 'actrState', 'lC', 'x', 'v', 'a', 'lane')
>>> bool(m.labels["crash"].any()), int(m.labels["init"].sum())
(True, 1)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import cast

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError, InvalidTypeError, ModelError
from ..models.model import LAYER_HINT, Dtmc, Valuations
from .scenario import Scenario
from .tables import D_LC_MAX, V_MAX, V_MIN, AccTable, ControlTable, DmTable, Tables

__all__ = ["build_human_dtmc", "build_human_dtmcs", "HUMAN_VARIABLES", "ADAS_VARIABLES", "CRASH_MARGIN",
           "A_MIN", "A_MAX"]

#: state variables of the human DTMC, in the order of the reference ``.sta`` files
HUMAN_VARIABLES = ("t", "crashed", "actrState", "lC", "x", "v", "a", "lane")
#: state variables of the ADAS MDP (``k_chosen`` before ``lane``, as in the reference)
ADAS_VARIABLES = ("t", "crashed", "actrState", "lC", "x", "v", "a", "k_chosen", "lane")
#: predicted gap (m) below which lane keeping behind the lead car crashes
CRASH_MARGIN = 6
#: range of the stored acceleration ``a`` in the MDP (SPEC.md section 6)
A_MIN, A_MAX = -3, 3

# internal column layout of a state matrix (n x 9 int64)
T, CR, MU, LC, X, V, A, K, LANE = range(9)
_NCOL = 9
_SC = 9         # the scenario column of a batched exploration (_Rules.batch)
_BOOL_COLS = {"crashed": CR, "lC": LC}
_COL_OF = {"t": T, "crashed": CR, "actrState": MU, "lC": LC, "x": X, "v": V, "a": A,
           "k_chosen": K, "lane": LANE}

# action codes -> labels (the accel labels are appended per build)
DRIVE, DEADLOCK, SUG_CL, SUG_DEC, SUG_CON, STEER0 = 0, 1, 2, 3, 4, 5
_BASE_ACTIONS = ("drive", "deadlock", "suggest_change_lane", "suggest_decelerate",
                 "suggest_continue", "steer_C1", "steer_C2", "steer_C3")
_ACCEL0 = len(_BASE_ACTIONS)


@dataclass(frozen=True, eq=False)
class _Rules:
    """Everything the successor function needs (one scenario, one system)."""

    driver: int
    v0: int
    v1: int
    x1: int
    length: int
    horizon: int
    control: ControlTable
    acc: AccTable
    dm: DmTable
    dm_at_end: bool = True          # human: D4 still fires at x = length
    suggest: bool = False
    gamma: float = 0.1
    a_dec: int = -1
    accel_deltas: tuple | None = None
    n_steer: int = 1                # 1 = human C1 rows only; 3 = steering actions
    lc_decimals: int | None = 2
    #: keep both lane-change branches whatever the estimate (interval models: a crash
    #: probability estimated as 0 or 1 still has an interval of positive width)
    keep_lc_branches: bool = False
    #: several scenarios explored together (:func:`build_human_dtmcs`): per scenario
    #: ``(driver, v0, v1, x1)`` arrays; the states get a 10th column, the scenario index
    batch: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------ key encoding
    @property
    def radices(self) -> np.ndarray:
        extra = [] if self.batch is None else [len(self.batch[0])]
        return np.array([self.horizon + 1, 2, 2, 2, self.length + 1, V_MAX - V_MIN + 1,
                         A_MAX - A_MIN + 1, 3, 2] + extra, dtype=np.int64)

    @property
    def offsets(self) -> np.ndarray:
        extra = [] if self.batch is None else [0]
        return np.array([0, 0, 1, 0, 0, V_MIN, A_MIN, 1, 1] + extra, dtype=np.int64)

    @cached_property
    def lc_branches(self) -> tuple[np.ndarray, np.ndarray]:
        """(crash, no crash) probabilities of every lane-change table row (see
        :func:`lc_branch_probabilities`)."""
        return lc_branch_probabilities(self.control, self.lc_decimals)

    def _cached(self, name, make):
        d = self.__dict__
        if name not in d:
            object.__setattr__(self, name, make())
        return d[name]

    @property
    def _weights(self) -> np.ndarray:
        """Mixed-radix place values: ``key = (row - offsets) @ weights``."""
        def make():
            rad = self.radices
            return np.array([int(np.prod(rad[j + 1:])) for j in range(len(rad))], np.int64)
        return self._cached("_w", make)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest value of every state column."""
        extra = [] if self.batch is None else [len(self.batch[0]) - 1]
        return self._cached("_bounds", lambda: (
            np.array([0, 0, 1, 0, 0, V_MIN, A_MIN, 1, 1] + [0] * len(extra)),
            np.array([self.horizon, 1, 2, 1, self.length, V_MAX, A_MAX, 3, 2] + extra)))

    def encode(self, rows: np.ndarray) -> np.ndarray:
        # one integer matrix-vector product (the keys stay far below 2**63: the product of
        # the radices is about 2e9 for the default road and horizon)
        return (rows - self._cached("_off", lambda: self.offsets)) @ self._weights


class _Branches:
    """Collects the branches (source, choice rank, action, probability, successor row, and
    the lane-change table row behind it: flat index, or -1; +1 crash / -1 no crash / 0)."""

    def __init__(self, track: bool = True, ncol: int = _NCOL):
        self.parts: list[tuple] = []
        self.ncol = ncol
        #: keep the table row and sign columns (only the interval models read them)
        self.track = track

    def add(self, idx, rank, action, prob, rows, table_row=-1, sign=0, keep_all=False):
        if not idx.size:                # most cases are empty in a layer: no numpy calls
            return
        n = idx.size
        if not isinstance(prob, np.ndarray):
            if prob <= 0.0 and not keep_all:        # zero-probability branches are dropped
                return
            if not self.track:      # scalars stay scalars until arrays()
                self.parts.append((idx, rank, action, float(prob), rows))
                return
            prob = np.full(n, prob, np.float64)
        elif not keep_all:
            keep = prob > 0.0
            if not keep.all():
                idx, prob, rows = idx[keep], prob[keep], rows[keep]
                if isinstance(table_row, np.ndarray):
                    table_row = table_row[keep]
                if isinstance(action, np.ndarray):
                    action = action[keep]
                if isinstance(rank, np.ndarray):
                    rank = rank[keep]
                n = idx.size
        if n:
            # scalars are expanded with np.full (np.broadcast_to costs ~5x more per call)
            if self.track:
                self.parts.append((idx, _full(rank, n, np.int64), _full(action, n, np.int64),
                                   prob, rows, _full(table_row, n, np.int64),
                                   np.full(n, sign, np.int8)))
            else:
                self.parts.append((idx, rank, action, prob, rows))

    def arrays(self):
        """(source, rank, action, probability, successor rows, table row, sign); without
        ``track`` the last two are None."""
        if not self.parts:
            e = np.zeros(0, np.int64)
            return (e, e, e, np.zeros(0), np.zeros((0, self.ncol), np.int64),
                    e if self.track else None, e.astype(np.int8) if self.track else None)
        parts = self.parts
        if self.track:
            return tuple(np.concatenate([p[j] for p in parts]) for j in range(7))
        counts = [p[0].size for p in parts]
        out = [np.concatenate([p[0] for p in parts])]
        for j, dtype in ((1, np.int64), (2, np.int64), (3, np.float64)):
            vals = [p[j] for p in parts]
            if not any(isinstance(v, np.ndarray) for v in vals):
                # per-part scalars: one repeat (the values np.full would give)
                out.append(np.repeat(np.array(vals, dtype), counts))
            else:
                out.append(np.concatenate([_full(v, c, dtype) for v, c in zip(vals, counts)]))
        out.append(np.concatenate([p[4] for p in parts]))
        return tuple(out) + (None, None)


def _sub(a, mask):
    """``a[mask]`` for a per-state parameter, ``a`` for a scalar one."""
    return a[mask] if isinstance(a, np.ndarray) else a


def _full(v, n: int, dtype) -> np.ndarray:
    return v if isinstance(v, np.ndarray) else np.full(n, v, dtype)


def _clamp_speed(v):
    # np.minimum/np.maximum: np.clip's Python wrapper costs more than the work on these
    # small arrays
    return np.minimum(np.maximum(v, V_MIN), V_MAX)


def _successors(S: np.ndarray, R: _Rules) -> tuple:
    """All branches out of the states ``S`` (one row per state), vectorised by case."""
    out = _Branches(track=R.keep_lc_branches, ncol=S.shape[1])
    t, x, v, lane = S[:, T], S[:, X], S[:, V], S[:, LANE]
    L, H = R.length, R.horizon
    alive = S[:, CR] == 0
    if R.batch is None:
        driver, v1, x1_0 = R.driver, R.v1, R.x1
    else:                   # per state: the parameters of its scenario
        sc = S[:, _SC]
        driver, v1, x1_0 = R.batch[0][sc], R.batch[2][sc], R.batch[3][sc]
    x1 = x1_0 + v1 * t
    dist = np.abs(x1 - x)
    pos = np.where(x < L, x > x1, True)

    def take(mask):
        idx = mask.nonzero()[0]
        return idx, (S[idx] if idx.size else S[:0])    # (an empty view: writes change nothing)

    # ---------------------------------------------------------------- D1-D4 (mu = 2)
    dm = alive & (S[:, MU] == 2)
    if dm.any():
        if not R.dm_at_end:
            dm &= x < L
        m12 = dm & (((lane == 2) & ~pos) | ((lane == 1) & pos))            # D1, D2
        idx, rows = take(m12)
        rows[:, MU] = 1
        out.add(idx, 0, DRIVE, 1.0, rows)

        m3 = dm & (lane == 1) & ~pos & (dist >= 1)                          # D3
        m4 = dm & (lane == 2) & pos & (dist >= 1)                           # D4
        idx, no = take(m3 | m4)                                             # D5: dist = 0
        if idx.size:
            # both lookups are valid at every D3/D4 state (dist >= 1): one picked per state
            d_i, drv = dist[idx], _sub(driver, idx)
            P = np.where(m3[idx], R.dm.p_lane1(drv, d_i, v[idx]), R.dm.p_lane2(drv, d_i))
            no[:, MU] = 1
            yes = no.copy()
            yes[:, LC] = 1
            if not R.suggest:
                out.add(idx, 0, DRIVE, P, yes)
                out.add(idx, 0, DRIVE, 1.0 - P, no)
            else:
                g = R.gamma
                out.add(idx, 0, SUG_CL, g + (1.0 - g) * P, yes)
                out.add(idx, 0, SUG_CL, (1.0 - g) * (1.0 - P), no)
                dec = no.copy()
                dec[:, A] = R.a_dec
                out.add(idx, 1, SUG_DEC, g, dec)    # merged with `no` when a = a_dec already
                out.add(idx, 1, SUG_DEC, (1.0 - g) * P, yes)
                out.add(idx, 1, SUG_DEC, (1.0 - g) * (1.0 - P), no)
                out.add(idx, 2, SUG_CON, (1.0 - g) * P, yes)
                out.add(idx, 2, SUG_CON, g + (1.0 - g) * (1.0 - P), no)

    # ---------------------------------------------------------------- C1-C3 (mu = 1, lane keeping)
    ctl = alive & (S[:, MU] == 1)
    has_ctl = bool(ctl.any())
    if has_ctl:                        # a layer often holds one step kind only
        keep = ctl & (S[:, LC] == 0) & (t < H)
        fits = x <= L - v
        gap = (x1 + v1) - (x + v)
        safe = gap >= CRASH_MARGIN

        def step(mask, *, advance=True):
            """t+1, mu=2, and x+v (advance) or x=length."""
            idx, rows = take(mask)
            if not idx.size:
                return idx, rows
            rows[:, T] += 1
            rows[:, MU] = 2
            if advance:
                rows[:, X] += rows[:, V]
            else:
                rows[:, X] = L
            return idx, rows

        c1 = keep & (lane == 1) & ~pos
        if c1.any():           # most layers hold few of the cases
            # C1, first sub-case: following; the human picks a_h from the acc table
            idx, rows = step(c1 & fits & safe & (dist >= 1))
            if idx.size:
                a_h = R.acc.lookup(dist[idx], v[idx])
                rows[:, V] = _clamp_speed(rows[:, V] + rows[:, A])
                if R.accel_deltas is None:
                    _check_values(R, A, a_h)        # the acc table's choice, stored as it is
                    rows[:, A] = a_h
                    out.add(idx, 0, DRIVE, 1.0, rows)
                else:
                    for j, da in enumerate(R.accel_deltas):
                        na = a_h + da
                        ok = (na >= A_MIN) & (na <= A_MAX)      # out-of-range options are removed
                        r = rows[ok].copy()
                        r[:, A] = na[ok]
                        out.add(idx[ok], j, _ACCEL0 + j, 1.0, r)
            idx, rows = step(c1 & fits & ~safe)                                 # crash while following
            if idx.size:
                rows[:, V] = _clamp_speed(rows[:, V] + rows[:, A])
                rows[:, CR] = 1
                out.add(idx, 0, DRIVE, 1.0, rows)
            idx, rows = step(c1 & ~fits & safe, advance=False)
            out.add(idx, 0, DRIVE, 1.0, rows)
            idx, rows = step(c1 & ~fits & ~safe, advance=False)
            if idx.size:
                rows[:, CR] = 1
                out.add(idx, 0, DRIVE, 1.0, rows)

        c2 = keep & (lane == 1) & pos
        if c2.any():           # most layers hold few of the cases
            idx, rows = step(c2 & fits)
            if idx.size:
                va = rows[:, V] + rows[:, A]
                inside = (va > V_MIN) & (va < V_MAX)
                rows[:, V] = _clamp_speed(va)
                rows[inside, A] = 0
                out.add(idx, 0, DRIVE, 1.0, rows)
            idx, rows = step(c2 & ~fits, advance=False)
            out.add(idx, 0, DRIVE, 1.0, rows)

        c3 = keep & (lane == 2)
        if c3.any():           # most layers hold few of the cases
            idx, rows = step(c3 & fits)
            if idx.size:
                rows[:, V] = _clamp_speed(rows[:, V] + rows[:, A])
                rows[:, A] = 0
                out.add(idx, 0, DRIVE, 1.0, rows)
            idx, rows = step(c3 & ~fits, advance=False)
            if idx.size:
                rows[:, V] = _clamp_speed(rows[:, V] + rows[:, A])
                out.add(idx, 0, DRIVE, 1.0, rows)

    # ---------------------------------------------------------------- C4 (mu = 1, lane change)
    if has_ctl:
        idx, base = take(ctl & (S[:, LC] == 1) & (dist >= 1))           # no horizon guard
    if has_ctl and idx.size:
        ct = R.control
        li = base[:, LANE] - 1
        di = np.minimum(dist[idx], D_LC_MAX) - 1
        vi = base[:, V] - V_MIN
        wi = _sub(v1, idx) - V_MIN
        for g in range(R.n_steer):
            dx = ct.dx[li, g, di, vi, wi]
            vf = ct.vf[li, g, di, vi, wi]
            dT = ct.dt[li, g, di, vi, wi]
            lc_c, lc_ok = R.lc_branches
            p_crash = lc_c[li, g, di, vi, wi]
            p_ok = lc_ok[li, g, di, vi, wi]
            act = DRIVE if R.n_steer == 1 else STEER0 + g
            trow = (np.ravel_multi_index((li, np.full_like(li, g), di, vi,
                                          np.full_like(li, wi)), ct.crash.shape)
                    if R.keep_lc_branches else -1)
            crash = base.copy()
            crash[:, MU] = 2
            crash[:, LC] = 0
            crash[:, CR] = 1
            crash[:, K] = g + 1
            out.add(idx, g, act, p_crash, crash, trow, 1, R.keep_lc_branches)
            ok = crash.copy()
            ok[:, CR] = 0
            bx, bt = base[:, X], base[:, T]
            ok[:, X] = np.where(bx <= L - dx, bx + dx, L)
            ok[:, T] = np.where(bt <= H - dT, bt + dT, H)
            ok[:, V] = vf
            ok[:, A] = 0
            ok[:, LANE] = 3 - base[:, LANE]
            # the only successor columns a lookup table sets unguarded (the other columns
            # are copied, clamped or guarded), checked on the branches that are kept
            kept = ok if R.keep_lc_branches else ok[p_ok > 0.0]
            for j in (T, X, V):
                _check_values(R, j, kept[:, j])
            out.add(idx, g, act, p_ok, ok, trow, -1, R.keep_lc_branches)
    return out.arrays()


def lc_branch_probabilities(control, lc_decimals: int | None = 2):
    """The two branch probabilities (crash, no crash) of every row of a control table.

    ``lc_decimals=None``: the table values ``p`` and ``1 - p``.  Otherwise, when every
    collision probability is a count ``k`` out of the table's run count ``n``
    (``control.runs``; 100 for the published tables, whatever the simulation used for
    mcadas's own), the exact fractions ``k/n`` and ``(n - k)/n``: for ``n = 100`` these are
    exactly the 2-decimal numbers the original generator prints, and for any other ``n`` they
    still sum to 1 (rounding ``1/400``-steps to 2 decimals does not).  A table whose values are
    not counts of its run count (the old 250-run table in the published format, which says
    nothing about its runs) is rounded to ``lc_decimals`` decimals like the generator
    (SPEC.md section 5.3, C4)."""
    p = np.asarray(control.crash, float)
    if lc_decimals is None:
        return p, 1.0 - p
    n = int(control.runs)
    k = p * n
    kr = np.rint(k)
    if n > 0 and bool((np.abs(k - kr) <= 1e-6).all()):
        return kr / n, (n - kr) / n
    return np.round(p, lc_decimals), np.round(1.0 - p, lc_decimals)


def _unique_first_inverse(a: np.ndarray):
    """``np.unique(a, return_index=True, return_inverse=True)`` (first occurrences) in a
    few direct calls: np.unique's own overhead dominates on BFS layers of a few dozen."""
    o = a.argsort(kind="stable")
    sa = a[o]
    flag = np.empty(sa.size, bool)
    flag[:1] = True
    np.not_equal(sa[1:], sa[:-1], out=flag[1:])
    inv = np.empty(a.size, np.int64)
    inv[o] = np.cumsum(flag) - 1
    return sa[flag], o[flag], inv


def _check_values(R: _Rules, j: int, vals: np.ndarray) -> None:
    """Column ``j`` of successor states: the values ``vals`` must lie in the column's
    domain (else a :class:`ModelError` naming the first value outside it)."""
    if not vals.size:
        return
    lo, hi = R.bounds
    if vals.min() >= lo[j] and vals.max() <= hi[j]:
        return
    bad = vals[(vals < lo[j]) | (vals > hi[j])][0]
    raise ModelError(f"a successor state has {ADAS_VARIABLES[j]} = {int(bad)}, outside "
                     f"{int(lo[j])}..{int(hi[j])} (inconsistent lookup tables?)")


def _check_domain(rows: np.ndarray, R: _Rules):
    lo, hi = R.bounds
    if rows.size and (rows.min(axis=0) >= lo).all() and (rows.max(axis=0) <= hi).all():
        return
    bad = (rows < lo) | (rows > hi)
    if bad.any():
        i, j = (int(k[0]) for k in np.nonzero(bad))
        name = ADAS_VARIABLES[j]
        raise ModelError(f"a successor state has {name} = {int(rows[i, j])}, outside "
                         f"{int(lo[j])}..{int(hi[j])} (inconsistent lookup tables?)")


@dataclass(frozen=True, eq=False)
class _Explored:
    states: np.ndarray      # n x 9, in id order (state 0 = initial)
    src: np.ndarray         # per transition entry
    dst: np.ndarray
    prob: np.ndarray
    row: np.ndarray         # per transition entry: global choice row
    row_state: np.ndarray   # per choice row
    row_action: np.ndarray  # per choice row (action code)
    dead: np.ndarray        # states that got a self-loop
    layers: int
    # per transition entry, only with R.keep_lc_branches (the interval models; else empty):
    table_row: np.ndarray   # flat lane-change table index or -1
    sign: np.ndarray        # +1 crash branch, -1 no-crash branch, 0


def _initial_rows(v0s) -> np.ndarray:
    """The initial state rows for the ego speeds ``v0s`` (t = 0, x = 0, right lane)."""
    init = np.zeros((len(v0s), _NCOL), np.int64)
    init[:, MU] = 1
    init[:, V] = v0s
    init[:, K] = 1
    init[:, LANE] = 1
    return init


#: up to this many states the known keys are kept in one sorted block
_ONE_BLOCK = 4096


def _explore(R: _Rules, v0s=None, *, chain: bool = False) -> _Explored:
    """Breadth-first reachability by frontier arrays (see the module docstring).

    ``v0s`` (distinct ego speeds, default ``(R.v0,)``): explore from all their initial
    states at once; state ``i`` is the initial state of ``v0s[i]``.  The rules do not
    depend on ``v0``, so the model of one ``v0`` is the part reachable from its state.

    ``chain`` (rules with one choice per state, the human chain): the entries are sorted
    by (source, successor) directly and the choice rows are not formed (``row`` is
    ``src``; ``row_state`` and ``row_action`` stay empty): a chain's matrix needs neither."""
    if R.batch is not None:          # one initial state per scenario, in order
        init = np.column_stack([_initial_rows(R.batch[1]), np.arange(len(R.batch[1]))])
    else:
        init = _initial_rows([R.v0] if v0s is None else list(v0s))
    _check_domain(init, R)
    ik = R.encode(init)
    io = np.argsort(ik, kind="stable")
    if np.any(ik[io][1:] == ik[io][:-1]):
        raise InvalidArgumentError("v0s must be distinct", parameter="v0s")
    known = [(ik[io], io.astype(np.int64))]     # sorted (keys, ids) blocks
    frontier, base, n = init, 0, len(init)
    track = R.keep_lc_branches      # the interval models read the lane-change table rows
    nr = 1 + max(3, R.n_steer, len(R.accel_deltas or ()))     # choice ranks per state
    states, src_l, dst_l, prob_l, row_l, rs_l, ra_l, dead_l = [init], [], [], [], [], [], [], []
    tab_l, sign_l = [], []
    n_rows, layers = 0, 0
    while len(frontier):
        layers += 1
        nf = len(frontier)
        # the successors' columns are checked where a lookup table sets them (_check_values)
        idx, rank, act, prob, rows, tab, sign = _successors(frontier, R)
        # deadlocks: a self-loop with probability 1 (PRISM/Storm "fix deadlocks")
        dead = np.flatnonzero(np.bincount(idx, minlength=nf) == 0)
        if dead.size:
            idx = np.concatenate([idx, dead])
            rank = np.concatenate([rank, np.zeros(dead.size, np.int64)])
            act = np.concatenate([act, np.full(dead.size, DEADLOCK)])
            prob = np.concatenate([prob, np.ones(dead.size)])
            rows = np.concatenate([rows, frontier[dead]])
            if track:
                tab = np.concatenate([tab, np.full(dead.size, -1, np.int64)])
                sign = np.concatenate([sign, np.zeros(dead.size, np.int8)])
            dead_l.append(base + dead)
        keys = R.encode(rows)
        uk, first, inv = _unique_first_inverse(keys)
        uid = np.empty(uk.size, np.int64)
        found = np.zeros(uk.size, bool)
        for bk, bi in known:
            hit = np.minimum(np.searchsorted(bk, uk), len(bk) - 1)
            f = bk[hit] == uk
            uid[f] = bi[hit[f]]
            found |= f
        new = np.flatnonzero(~found)
        order = first[new].argsort(kind="stable")       # BFS order = first appearance
        new_ids = np.empty(new.size, np.int64)
        new_ids[order] = n + np.arange(new.size)
        uid[new] = new_ids
        n_next = n + new.size
        if new.size:
            # the known keys are a few sorted blocks of decreasing size (a binary counter:
            # equal-sized neighbours merge), so a layer costs O(layer * log blocks) and
            # the merges O(n log layers) in all, instead of merging every layer into one
            # table of all states; a stable sort of two sorted runs is one linear merge
            known.append((uk[new], new_ids))
            # (while there are few states, one block: a lookup costs six numpy calls per
            # block, more than re-sorting a few hundred keys)
            while len(known) > 1 and (len(known[-2][0]) <= 2 * len(known[-1][0])
                                      or n_next <= _ONE_BLOCK):
                (ak, ai), (bk, bi) = known[-2], known[-1]
                kk = np.concatenate([ak, bk])
                o = kk.argsort(kind="stable")
                known[-2:] = [(kk[o], np.concatenate([ai, bi])[o])]
        if chain:
            # one choice per state: the order of (choice row, successor) below is the
            # order of (source, successor)
            dst = uid[inv]
            eo = (idx * n_next + dst).argsort(kind="stable")
            s_eo = base + idx[eo]
            src_l.append(s_eo)
            dst_l.append(dst[eo])
            prob_l.append(prob[eo])
            row_l.append(s_eo)
            if track:
                tab_l.append(tab[eo])
                sign_l.append(sign[eo])
            frontier = rows[first[new[order]]] if new.size else rows[:0]   # in id order
            states.append(frontier)
            base, n = n, n + new.size
            continue
        # choices of this layer: unique (source, rank), already grouped by source state
        # (a table over the frontier's nf * nr (state, rank) slots: no sort)
        ck = idx * nr + rank
        used = np.zeros(nf * nr, bool)
        used[ck] = True
        uck = np.flatnonzero(used)
        slot_row = np.cumsum(used) - 1
        cinv = slot_row[ck]
        row_act = np.empty(uck.size, np.int64)
        row_act[cinv] = act
        # entries sorted by (choice row, successor), stable (duplicates keep their order):
        # the model constructors then find them sorted and skip their sort of all entries
        dst = uid[inv]
        eo = (cinv * n_next + dst).argsort(kind="stable")
        src_l.append(base + idx[eo])
        dst_l.append(dst[eo])
        prob_l.append(prob[eo])
        if track:
            tab_l.append(tab[eo])
            sign_l.append(sign[eo])
        row_l.append(n_rows + cinv[eo])
        rs_l.append(base + uck // nr)
        ra_l.append(row_act)
        n_rows += uck.size
        frontier = rows[first[new[order]]] if new.size else rows[:0]   # in id order
        states.append(frontier)
        base, n = n, n + new.size
    cat = np.concatenate
    e = np.zeros(0, np.int64)
    return _Explored(cat(states), cat(src_l), cat(dst_l), cat(prob_l), cat(row_l),
                     cat(rs_l) if rs_l else e, cat(ra_l) if ra_l else e,
                     cat(dead_l) if dead_l else e, layers,
                     cat(tab_l) if track else e, cat(sign_l) if track else e.astype(np.int8))


def _transition_matrix(E: _Explored, *, chain: bool) -> sp.csr_matrix:
    """The transition matrix of an exploration (rows: states of a chain, else choices), in
    CSR directly: :func:`_explore` emits the entries sorted by (row, successor), so equal
    neighbours (two branches of one choice into one state) are summed like scipy's
    ``sum_duplicates`` and no COO conversion, sort or copy is needed.  Marked as handed
    over: the model takes the arrays as they are."""
    rows = E.src if chain else E.row
    nrows = len(E.states) if chain else len(E.row_state)
    dst, prob = E.dst, E.prob
    if dst.size > 1:
        same = (rows[1:] == rows[:-1]) & (dst[1:] == dst[:-1])
        if same.any():
            start = np.flatnonzero(np.concatenate([[True], ~same]))
            prob = np.add.reduceat(prob, start)
            rows, dst = rows[start], dst[start]
    big = max(dst.size, nrows, len(E.states)) >= 2**31
    idx = np.int64 if big else np.int32
    indptr = np.zeros(nrows + 1, idx)
    np.cumsum(np.bincount(rows, minlength=nrows), out=indptr[1:])
    P = sp.csr_matrix((prob, dst.astype(idx), indptr), shape=(nrows, len(E.states)))
    P._mcadas_owned = True     # read by Model.__post_init__
    return P


def _valuations(states: np.ndarray, names) -> Valuations:
    if states.size and -2**15 <= int(states.min()) and int(states.max()) < 2**15:
        # one transposing pass into contiguous 16-bit columns (the values are the same;
        # Valuations narrows each to the type it would pick from the int64 column)
        by_col = np.ascontiguousarray(states.T, dtype=np.int16)
    else:
        by_col = states.T
    cols = {}
    for name in names:
        c = by_col[_COL_OF[name]]
        cols[name] = c.astype(bool) if name in _BOOL_COLS else c
    return Valuations(tuple(names), cols)


def _labels(E: _Explored, length: int, n_init: int = 1) -> dict:
    n = len(E.states)
    crashed = E.states[:, CR] == 1
    dead = np.zeros(n, bool)
    dead[E.dead] = True
    init = np.zeros(n, bool)
    init[:n_init] = True
    return {"init": init, "crash": crashed, "crashed": crashed.copy(),
            "end": E.states[:, X] == length, "deadlock": dead}


def _with_layer_hint(model, states: np.ndarray, horizon: int):
    """Leave the builder's layering on ``model`` (:data:`mcadas.models.model.LAYER_HINT`):
    ``2 (horizon - t) + 1``, one more at decision-making states (mu = 2), and 0 for crashed
    states.  Every step either decides (mu 2 -> 1 at the same t) or moves on (mu 1 -> 2,
    t grows, or a crash branch, absorbing), so the number strictly decreases along every
    transition but a self-loop, except for a lane change that starts at the horizon
    itself (t stays at the cap); the engine checks it and searches the graph only
    then."""
    h = 2 * (horizon - states[:, T]) + 1
    h += states[:, MU] == 2
    h[states[:, CR] == 1] = 0
    object.__setattr__(model, LAYER_HINT, h.astype(np.int32))
    return model


def _human_control(tables: Tables) -> ControlTable:
    return tables.control.human()


def _check_tables(tables) -> None:
    if not isinstance(tables, Tables):
        raise InvalidTypeError(f"tables must be a mcadas.adas.tables.Tables (see load_tables), "
                               f"got {type(tables).__name__}")


def _check_decimals(lc_decimals):
    if lc_decimals is not None and (isinstance(lc_decimals, bool)
                                    or not isinstance(lc_decimals, (int, np.integer))
                                    or lc_decimals < 0):
        raise InvalidArgumentError(f"lc_decimals must be None or a non-negative int, got "
                                   f"{lc_decimals!r}", parameter="lc_decimals")


def build_human_dtmc(scenario: Scenario, tables: Tables, *, end_absorbing: bool = False,
                     lc_decimals: int | None = 2) -> Dtmc:
    """Build the reachable human-vehicle DTMC M_h of SPEC.md section 5.

    Parameters
    ----------
    scenario : Scenario
        Driver type, speeds and lead-car position; ``scenario.horizon`` (default 30) is
        ``max_time`` and ``scenario.length`` (default 500) the road length.
    tables : Tables
        The three lookup tables (:func:`mcadas.adas.tables.load_tables`).  With a
        3-gain-set control table only the C1 rows (the human's own steering law) are used.
    end_absorbing : bool, optional
        ``False`` (default, the repository code): ``x = length`` is not absorbing, the car keeps
        driving (and may change back to the right lane) until the horizon.  ``True`` disables the
        decision-making step at ``x = length`` as in the ADAS MDP (SPEC.md section 12, B12); on the
        headline scenario this gives 112 instead of 153 states and the same F-crash / F-end values.
    lc_decimals : int or None, optional
        The original generator prints the two lane-change branch probabilities with 2 decimals
        (SPEC.md section 5.3, C4); ``2`` (default) reproduces that, ``None`` uses the table values
        exactly.  It only matters for tables whose probabilities have more decimals (the old
        250-run table).

    Returns
    -------
    Dtmc
        States numbered in BFS order (state 0 is the initial state); valuations
        ``t, crashed, actrState, lC, x, v, a, lane``; labels ``init``, ``crash`` and
        ``crashed`` (the same mask), ``end`` (``x = length``) and ``deadlock`` (states given a
        self-loop).

    Examples
    --------
    See the module docstring and ``docs/adas-models.md``.
    """
    R = _human_rules(scenario, tables, end_absorbing=end_absorbing, lc_decimals=lc_decimals)
    E = _explore(R, chain=True)
    return _with_layer_hint(
        Dtmc(_transition_matrix(E, chain=True), initial_states=[0],
             labels=_labels(E, R.length), valuations=_valuations(E.states, HUMAN_VARIABLES)),
        E.states, R.horizon)


def build_human_dtmcs(scenarios: Sequence[Scenario], tables: Tables, *,
                      end_absorbing: bool = False, lc_decimals: int | None = 2) -> list[Dtmc]:
    """:func:`build_human_dtmc` for many scenarios at once: the same models (identical
    arrays), built by one breadth-first exploration of all of them together (a scenario
    index in the state), so the numpy calls per BFS layer are shared by all scenarios
    instead of repeated for each (the chains are ~40 layers of a few states each, their
    cost is those calls).  Scenarios with different horizons or road lengths are explored
    in separate groups.

    >>> from mcadas.adas.tables import Tables
    >>> tables = Tables.constant(crash=0.1)
    >>> scen = [Scenario("average", 25, 15, 50), Scenario("cautious", 30, 20, 40)]
    >>> [m.n_states for m in build_human_dtmcs(scen, tables)] == [
    ...     build_human_dtmc(s, tables).n_states for s in scen]
    True
    """
    scenarios = list(scenarios)
    out: list[Dtmc | None] = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    for i, sc in enumerate(scenarios):
        R0 = _human_rules(sc, tables, end_absorbing=end_absorbing, lc_decimals=lc_decimals)
        groups.setdefault((R0.horizon, R0.length), []).append(i)
    for idx in groups.values():
        group = [scenarios[i] for i in idx]

        def col(f: str) -> np.ndarray:
            return np.array([getattr(s, f) for s in group], np.int64)

        R = replace(_human_rules(group[0], tables, end_absorbing=end_absorbing,
                                 lc_decimals=lc_decimals),
                    batch=(col("driver"), col("v0"), col("v1"), col("x1")))
        for i, m in zip(idx, _split_chains(_explore(R, chain=True), R)):
            out[i] = m
    return [m for m in out if m is not None]


def _split_chains(E: _Explored, R: _Rules) -> list[Dtmc]:
    """The chain of each scenario of a batched exploration: its states keep their relative
    (breadth-first) order, which is the order of its own exploration."""
    k = len(R.batch[0]) if R.batch is not None else 1
    sc = E.states[:, _SC]
    n = sc.size
    order = np.argsort(sc, kind="stable")              # states grouped by scenario
    bounds = np.searchsorted(sc[order], np.arange(k + 1))
    local = np.empty(n, np.int64)
    local[order] = np.arange(n) - np.repeat(bounds[:-1], np.diff(bounds))
    esc = sc[E.src]
    eorder = np.argsort(esc, kind="stable")            # entries grouped, order kept
    ebounds = np.searchsorted(esc[eorder], np.arange(k + 1))
    src, dst, prob = local[E.src[eorder]], local[E.dst[eorder]], E.prob[eorder]
    dead_sc = sc[E.dead]
    out = []
    for j in range(k):
        a, b = ebounds[j], ebounds[j + 1]
        states = E.states[order[bounds[j]:bounds[j + 1]], :_NCOL]
        Ej = _Explored(states, src[a:b], dst[a:b], prob[a:b], src[a:b], src[:0], src[:0],
                       local[E.dead[dead_sc == j]], E.layers, src[:0], src[:0])
        out.append(_with_layer_hint(
            Dtmc(_transition_matrix(Ej, chain=True), initial_states=[0],
                 labels=_labels(Ej, R.length), valuations=_valuations(states, HUMAN_VARIABLES)),
            states, R.horizon))
    return out


def _human_rules(scenario, tables, *, end_absorbing=False, lc_decimals=2,
                 keep_lc_branches=False) -> _Rules:
    if not isinstance(scenario, Scenario):
        raise InvalidTypeError(f"scenario must be a mcadas.adas.scenario.Scenario, "
                               f"got {type(scenario).__name__}")
    _check_tables(tables)
    _check_decimals(lc_decimals)
    return _Rules(driver=cast(int, scenario.driver), v0=scenario.v0, v1=scenario.v1,
                  x1=scenario.x1,
                  length=scenario.length, horizon=scenario.horizon_for("human"),
                  control=_human_control(tables), acc=tables.acc, dm=tables.dm,
                  dm_at_end=not end_absorbing, lc_decimals=lc_decimals,
                  keep_lc_branches=keep_lc_branches)

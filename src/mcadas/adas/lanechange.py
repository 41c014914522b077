"""Vectorised Monte-Carlo simulator of one lane change under the ACT-R control laws (SPEC 3.1).

This is mcadas's own generator of the lane-change ("control") table.  Every run of every
table row is one lane of a set of flat arrays; all runs step in lockstep (0.5 s per step) and
runs that have finished are dropped from the working set.  Only the loop over time steps is
a Python loop.

Semantics (SPEC.md section 3.1, kept with all its quirks):

* point-mass kinematics: ``a_y = sin(dphi)``, ``a_x = dpsi``; the velocity update comes first
  (the v_x update is *skipped* if it would reach ``>= v_cap``), then the position update
  ``x += v_x dt + a_x dt^2 / 2`` with the **new** velocities;
* steering: ``theta_near = tan((y* - y)/4)``, ``theta_far = tan((y* - y)/10)`` (tan, not
  arctan), ``dphi = k_far dtheta_far + k_near dtheta_near + k_I min(theta_near, theta_max) dt``;
* longitudinal law: ``thw = min(3 + n0, (x_lead - x + n)/v_x)`` (the lead term only if the lead
  car is ahead and within 0.2 m laterally), ``a_x = k_car (thw - thw_prev) +
  k_follow (thw - t_hw_follow) dt``; ``thw_prev`` starts at ``(x_lead - x)/v_x`` (negative for
  the return manoeuvre); ``n0, n ~ N(0, sigma^2)`` are drawn fresh at every step;
* per step: collision check on the current positions, ego update, lead car update, ``t += dt``;
  after the loop a run whose ``t`` is not whole coasts half a step without acceleration;
* aggregation over the runs of a row as in the original (MATLAB ``round``, the double
  subtraction of ``d`` in ``delta_x1`` for the return manoeuvre, ``vf1 >= vi1``).

Random numbers: the rows are cut into fixed blocks of :data:`BLOCK_ROWS` rows; block ``b``
of a call with stream number ``s`` draws its noise from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(s, b)))``, two standard normals per
run and step.  The results therefore depend only on ``(rows, runs, seed, stream)``, not on the
memory chunk size.  :func:`simulate_control_table` uses stream ``g`` for gain set ``g``, so the
C1 part of a 3-gain table is identical to the human table of the same seed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InvalidArgumentError, InvalidTypeError
from .tables import (ADAS_GAINS, D_LC_MAX, HUMAN_GAINS, N_V, V_MAX, V_MIN, ControlTable)

#: Version of the simulator semantics; part of every cache key.  Bump on any change that can
#: alter a simulated number.
SIM_VERSION = 2
#: Rows per random-number block (fixed: part of the reproducibility contract).
BLOCK_ROWS = 64

__all__ = ["SIM_VERSION", "LaneChangeParams", "LaneChangeResult", "simulate_lane_changes",
           "simulate_control_table", "control_table_keys", "round_half_away", "HUMAN_GAINS",
           "ADAS_GAINS"]


def round_half_away(x, decimals: int = 0):
    """MATLAB ``round``: round half away from zero.

    A tiny relative tolerance (1e-9 of a unit in the last kept decimal) makes values that are
    halves up to floating-point error round away from zero, as their exact value would.

    Parameters
    ----------
    x : array_like
        Values to round.
    decimals : int, optional
        Number of decimals to keep.

    Returns
    -------
    numpy.ndarray
        Rounded values (float).

    Examples
    --------
    >>> round_half_away([0.5, 1.5, -0.5, 2.675], 0).tolist()
    [1.0, 2.0, -1.0, 3.0]
    >>> float(round_half_away(0.125, 2))
    0.13
    """
    x = np.asarray(x, dtype=float)
    scale = 10.0 ** decimals
    y = np.abs(x) * scale
    return np.sign(x) * np.floor(y + 0.5 + 1e-9) / scale


@dataclass(frozen=True)
class LaneChangeParams:
    """Constants of the lane-change simulation (SPEC 2.1 and 2.2); defaults are the paper's.

    Attributes
    ----------
    dt : float
        Simulation step (s).
    y_right, y_left : float
        Lane centres (m): lane 1 (right) and lane 2 (left).
    near, far : float
        Look-ahead of the near and far points (m).
    theta_max : float
        Upper cap on theta_near in the integral term (rad).
    k_car, k_follow, thw_follow : float
        Longitudinal-law gains and desired following headway (s).
    thw_default : float
        Headway used when no car is ahead in the same lane (s), plus noise.
    same_lane : float
        Lateral offset below which the lead car counts as being in the ego's lane (m).
    noise_sigma : float
        Standard deviation of the distance-perception noise (m).
    v_cap : float
        A v_x update that would reach ``>= v_cap`` is skipped (m/s).
    tol : float
        Lane change is complete when ``|y - y*| < tol`` (m).
    x_max : float
        Loop guard: a run stops when ``x >= x_max`` (m).
    box_length, box_width : float
        Collision box of both cars (m).
    max_steps : int
        Safety net of this implementation (not in the original): a run still going after this
        many steps raises :class:`mcadas.errors.NumericalError`.
    """

    dt: float = 0.5
    y_right: float = 7.4 / 4
    y_left: float = 3 * 7.4 / 4
    near: float = 4.0
    far: float = 10.0
    theta_max: float = 1.57
    k_car: float = 3.0
    k_follow: float = 1.0
    thw_follow: float = 1.0
    thw_default: float = 3.0
    same_lane: float = 0.2
    noise_sigma: float = 2.0
    v_cap: float = 34.0
    tol: float = 0.02
    x_max: float = 500.0
    box_length: float = 4.8
    box_width: float = 1.9
    max_steps: int = 4000

    def as_dict(self) -> dict:
        """All constants as a plain dict (used in cache keys)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class LaneChangeResult:
    """Aggregated outcome of ``runs`` simulations for each of ``m`` rows (arrays of shape (m,)).

    Attributes
    ----------
    crash : ndarray of float
        ``Acc?``: fraction of runs with a collision.
    dx : ndarray of int
        ``delta_x1`` (for origin lane 2: displacement minus ``d``, minus ``d`` again).
    vf : ndarray of int
        ``vf1 = max(round(mean final v_x), vi1)``.
    dx2 : ndarray of int
        ``delta_x2``.
    dt : ndarray of int
        ``delta_t = round(mean duration)``.
    mean_duration : ndarray of float
        Mean run duration (s) before rounding.
    est_x : ndarray of float
        Unrounded fitted displacement at ``delta_t`` (NaN if every run collided).
    runs : int
        Runs per row.
    steps : int
        Total number of simulated run-steps (for throughput figures).
    """

    crash: np.ndarray
    dx: np.ndarray
    vf: np.ndarray
    dx2: np.ndarray
    dt: np.ndarray
    mean_duration: np.ndarray
    est_x: np.ndarray
    runs: int
    steps: int


def _as_rows(o_lane, d, vi1, vi2, gains):
    g = np.asarray(gains, dtype=float)
    keys = [np.atleast_1d(np.asarray(a)) for a in (o_lane, d, vi1, vi2)]
    if any(k.ndim != 1 for k in keys):
        raise InvalidArgumentError("o_lane, d, vi1, vi2 must be scalars or 1-D arrays")
    if g.ndim == 2:     # one gain triple per row: the keys broadcast against it too
        keys.append(np.zeros(g.shape[0]))
    try:
        o_lane, d, vi1, vi2 = np.broadcast_arrays(*keys)[:4]
    except ValueError:
        raise InvalidArgumentError(f"row keys and gains do not broadcast: shapes "
                                   f"{[k.shape for k in keys]}") from None
    m = o_lane.shape[0]
    if g.shape == (3,):
        g = np.broadcast_to(g, (m, 3))
    if g.shape != (m, 3):
        raise InvalidArgumentError(f"gains must be (k_far, k_near, k_I) or an array of shape "
                                   f"({m}, 3), got shape {g.shape}", parameter="gains")
    if not np.isin(o_lane, (1, 2)).all():
        raise InvalidArgumentError("o_lane must be 1 (right -> left) or 2 (left -> right)")
    if (np.asarray(vi1) <= 0).any():
        raise InvalidArgumentError("vi1 must be positive")
    return (o_lane.astype(np.int64), d.astype(float), vi1.astype(float), vi2.astype(float),
            np.ascontiguousarray(g))


def _power_sums(max_k: int, dt: float) -> np.ndarray:
    """``P[p, K] = sum_{j=0}^{K} (j dt)^p`` for p = 0..4 (moments of the sample times)."""
    t = np.arange(max_k + 1) * dt
    return np.cumsum(t[None, :] ** np.arange(5)[:, None], axis=1)


def _simulate_block_set(o_lane, d, vi1, vi2, gains, runs, seed, stream, block_ids, p):
    """Simulate the rows of a chunk (made of whole RNG blocks); returns per-run raw results."""
    from ..errors import NumericalError

    m = o_lane.shape[0]
    n = m * runs
    # one generator per block of BLOCK_ROWS rows
    bounds = []
    start = 0
    for b in block_ids:
        stop = min(start + BLOCK_ROWS, m)
        gen = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(stream), int(b))))
        bounds.append((gen, start * runs, stop * runs))
        start = stop

    rep = (lambda a: np.repeat(a, runs))
    lane1 = rep(o_lane == 1)
    d_r = rep(d)
    ystar = np.where(lane1, p.y_left, p.y_right)
    x = np.where(lane1, 0.0, d_r)
    y = np.where(lane1, p.y_right, p.y_left)
    xl = np.where(lane1, d_r, 0.0)
    yl = p.y_right                      # the other car keeps to the right lane
    vx = rep(vi1).copy()
    vy = np.zeros(n)
    v2 = rep(vi2)
    kf, kn, ki = (rep(gains[:, j]) for j in range(3))
    shift = np.where(lane1, 0.0, d_r)   # x samples of the return manoeuvre are fitted as x - d
    tn_prev = np.zeros(n)
    tf_prev = np.zeros(n)
    thw_prev = (xl - x) / vx
    coll = np.zeros(n, dtype=bool)
    # sums over the samples (t_j, x_j - shift), j = 0..K (t_0 = 0 is the start position)
    s0 = x - shift
    s1 = np.zeros(n)
    s2 = np.zeros(n)
    idx = np.arange(n)

    out_coll = np.zeros(n, dtype=bool)
    out_vx = np.zeros(n)
    out_k = np.zeros(n, dtype=np.int64)
    out_s = np.zeros((3, n))

    dt = p.dt
    half_dt2 = 0.5 * dt * dt
    sig = p.noise_sigma
    k = 0
    steps = 0
    while idx.size:
        act = (x < p.x_max) & (np.abs(y - ystar) >= p.tol)
        if not act.all():
            fin = ~act
            xf, vxf = x[fin], vx[fin]
            kf_ = k
            # coast one half step if t is not a whole number: x += v_x dt, no acceleration
            if k % 2:
                xf = xf + vxf * dt
                kf_ = k + 1
                tk = kf_ * dt
                xs = xf - shift[fin]
                a0, a1, a2 = s0[fin] + xs, s1[fin] + tk * xs, s2[fin] + tk * tk * xs
            else:
                a0, a1, a2 = s0[fin], s1[fin], s2[fin]
            j = idx[fin]
            out_coll[j] = coll[fin]
            out_vx[j] = vxf
            out_k[j] = kf_
            out_s[0, j], out_s[1, j], out_s[2, j] = a0, a1, a2
            keep = np.flatnonzero(act)      # integer take is faster than boolean masks
            (idx, x, y, xl, vx, vy, v2, ystar, kf, kn, ki, shift, tn_prev, tf_prev, thw_prev,
             coll, s0, s1, s2) = (a.take(keep) for a in (
                idx, x, y, xl, vx, vy, v2, ystar, kf, kn, ki, shift, tn_prev, tf_prev,
                thw_prev, coll, s0, s1, s2))
            if not idx.size:
                break
        if k >= p.max_steps:
            raise NumericalError(f"{idx.size} lane-change runs still unfinished after "
                                 f"{p.max_steps} steps (max_steps)")
        # noise: every block draws 2 normals per run at every step (finished runs included),
        # so the draws seen by a run do not depend on which other runs are still active
        noise = np.empty((2, n))
        for gen, a, b in bounds:
            noise[:, a:b] = gen.standard_normal((2, b - a))
        noise = (noise if idx.size == n else noise.take(idx, axis=1)) * sig

        # (1) collision check on the current positions
        coll |= (np.abs(x - xl) < p.box_length) & (np.abs(y - yl) < p.box_width)
        # (2) ego control update
        ey = ystar - y
        tn = np.tan(ey / p.near)
        tf = np.tan(ey / p.far)
        dphi = kf * (tf - tf_prev) + kn * (tn - tn_prev) + ki * np.minimum(tn, p.theta_max) * dt
        ay = np.sin(dphi)
        thw = p.thw_default + noise[0]
        ahead = (xl > x) & (np.abs(yl - y) < p.same_lane)
        thw = np.where(ahead, np.minimum(thw, (xl - x + noise[1]) / vx), thw)
        ax = p.k_car * (thw - thw_prev) + p.k_follow * (thw - p.thw_follow) * dt
        vnew = vx + ax * dt
        vx = np.where(vnew < p.v_cap, vnew, vx)
        vy = vy + ay * dt
        x = x + vx * dt + ax * half_dt2
        y = y + vy * dt + ay * half_dt2
        tn_prev, tf_prev, thw_prev = tn, tf, thw
        # (3) lead car, (4) time
        xl = xl + v2 * dt
        k += 1
        steps += idx.size
        tk = k * dt
        xs = x - shift
        s0 = s0 + xs
        s1 = s1 + tk * xs
        s2 = s2 + tk * tk * xs
    return out_coll, out_vx, out_k, out_s, steps


def _aggregate(o_lane, d, vi1, vi2, runs, coll, vxf, kfin, sx, p):
    """Per-row aggregation of the raw per-run results (SPEC 3.1, 'Aggregation')."""
    m = o_lane.shape[0]
    coll = coll.reshape(m, runs)
    ok = ~coll
    crash = coll.sum(axis=1) / runs
    dur = kfin.reshape(m, runs) * p.dt
    mean_dur = dur.mean(axis=1)
    delta_t = round_half_away(mean_dur)
    vf = np.maximum(round_half_away(vxf.reshape(m, runs).mean(axis=1)), vi1)
    # quadratic least squares through all (t, x) samples of the non-colliding runs
    P = _power_sums(int(kfin.max()), p.dt)                      # (5, K+1)
    K = kfin.reshape(m, runs)
    S = np.stack([(P[q][K] * ok).sum(axis=1) for q in range(5)], axis=1)    # (m, 5)
    T = np.stack([(sx[q].reshape(m, runs) * ok).sum(axis=1) for q in range(3)], axis=1)
    any_ok = ok.any(axis=1)
    A = S[:, [[0, 1, 2], [1, 2, 3], [2, 3, 4]]]                  # (m, 3, 3)
    est = np.full(m, np.nan)
    # fewer than 3 distinct sample times (only with a degenerate x_max): minimum-norm fit
    k_ok = np.where(ok, K, -1).max(axis=1)
    for rows, solver in ((any_ok & (k_ok >= 2), np.linalg.solve),
                         (any_ok & (k_ok < 2), lambda a, b: np.linalg.pinv(a) @ b)):
        if rows.any():
            c = solver(A[rows], T[rows][:, :, None])[:, :, 0]
            te = delta_t[rows]
            est[rows] = c[:, 0] + c[:, 1] * te + c[:, 2] * te * te
    est_x = np.where(any_ok, round_half_away(np.nan_to_num(est)), 0.0)
    lane1 = o_lane == 1
    dx = np.where(lane1, round_half_away(est_x), round_half_away(est_x - d))
    dx2 = np.where(lane1, round_half_away(vi2 * delta_t - d), vi2 * delta_t)
    return crash, dx, vf, dx2, delta_t, mean_dur, est


def _make_progress(progress, total, desc):
    from ..progress import Progress

    if isinstance(progress, Progress):
        return progress
    if progress is None or isinstance(progress, (bool, str)):
        return Progress(total, desc, mode=progress, unit="rows")
    raise InvalidTypeError("progress must be None, a bool, a mode (auto, bar, log, none) or a "
                           "mcadas.progress.Progress")


def simulate_lane_changes(o_lane, d, vi1, vi2, gains=HUMAN_GAINS[0], *, runs: int = 100,
                          seed: int = 0, params: LaneChangeParams | None = None,
                          stream: int = 0, chunk_runs: int = 400_000,
                          progress=False) -> LaneChangeResult:
    """Simulate ``runs`` noisy lane changes for each row and aggregate them.

    Parameters
    ----------
    o_lane, d, vi1, vi2 : array_like of int
        Row keys (broadcast together to 1-D): origin lane (1 = right -> left, 2 = left -> right),
        initial gap (m), ego speed and other car's speed (m/s).  Any positive numbers work; the
        table uses d = 1..43 and speeds 15..34.
    gains : sequence of 3 floats or array of shape (m, 3)
        ``(k_far, k_near, k_I)`` for every row, or one triple for all rows.
    runs : int, optional
        Monte-Carlo runs per row (default 100, as in the published table).
    seed : int, optional
        Seed of the random numbers (reproducible; see the module docstring).
    params : LaneChangeParams, optional
        Simulation constants; defaults to the paper's.
    stream : int, optional
        Independent random stream number for the same seed (default 0).
    chunk_runs : int, optional
        Upper bound on the number of runs simulated at once (memory: about 400 bytes each;
        at least one block of 64 rows is simulated at once).  Does not change the results.
    progress : bool, None or mcadas.progress.Progress, optional
        Progress bar over rows (``None``: only on a terminal; default off).

    Returns
    -------
    LaneChangeResult

    Examples
    --------
    >>> r = simulate_lane_changes(1, [5, 30], 25, 15, runs=20, seed=1)
    >>> r.crash.shape, int(r.dt[1])
    ((2,), 6)
    """
    p = params or LaneChangeParams()
    runs = int(runs)
    if runs < 1:
        raise InvalidArgumentError("runs must be at least 1")
    o_lane, d, vi1, vi2, g = _as_rows(o_lane, d, vi1, vi2, gains)
    m = o_lane.shape[0]
    n_blocks = -(-m // BLOCK_ROWS)
    blocks_per_chunk = max(1, int(chunk_runs) // (BLOCK_ROWS * runs))
    coll = np.zeros(m * runs, dtype=bool)
    vxf = np.zeros(m * runs)
    kfin = np.zeros(m * runs, dtype=np.int64)
    sx = np.zeros((3, m * runs))
    steps = 0
    from contextlib import nullcontext

    from ..progress import Progress

    bar = _make_progress(progress, m, "lane-change table")
    # a Progress passed in is updated but not opened/closed here (the caller owns it)
    with (nullcontext(bar) if isinstance(progress, Progress) else bar):
        for b0 in range(0, n_blocks, blocks_per_chunk):
            b1 = min(b0 + blocks_per_chunk, n_blocks)
            r0, r1 = b0 * BLOCK_ROWS, min(b1 * BLOCK_ROWS, m)
            sl = slice(r0 * runs, r1 * runs)
            c, v, kk, s, st = _simulate_block_set(o_lane[r0:r1], d[r0:r1], vi1[r0:r1],
                                                  vi2[r0:r1], g[r0:r1], runs, seed, stream,
                                                  range(b0, b1), p)
            coll[sl], vxf[sl], kfin[sl], sx[:, sl] = c, v, kk, s
            steps += st
            bar.update(r1 - r0)
    crash, dx, vf, dx2, dt, mean_dur, est = _aggregate(o_lane, d, vi1, vi2, runs, coll, vxf,
                                                       kfin, sx, p)
    return LaneChangeResult(crash, dx.astype(np.int64), vf.astype(np.int64),
                            dx2.astype(np.int64), dt.astype(np.int64), mean_dur, est, runs,
                            steps)


def control_table_keys(n_gains: int = 1):
    """Row keys of a full control table in array order ``[lane, gain, d, vi1, vi2]``.

    Returns
    -------
    o_lane, gain_index, d, vi1, vi2 : ndarray of int, each of shape (2 * G * 43 * 20 * 20,)
    """
    lane, k, d, v1, v2 = np.meshgrid(np.arange(1, 3), np.arange(n_gains),
                                     np.arange(1, D_LC_MAX + 1), np.arange(V_MIN, V_MAX + 1),
                                     np.arange(V_MIN, V_MAX + 1), indexing="ij")
    return lane.ravel(), k.ravel(), d.ravel(), v1.ravel(), v2.ravel()


def simulate_control_table(gains=HUMAN_GAINS, *, runs: int = 100, seed: int = 0,
                           params: LaneChangeParams | None = None, chunk_runs: int = 400_000,
                           progress=None) -> ControlTable:
    """Simulate a whole lane-change table (2 x 43 x 20 x 20 keys per gain set).

    Parameters
    ----------
    gains : sequence of (k_far, k_near, k_I), optional
        Steering gain sets: :data:`~mcadas.adas.tables.HUMAN_GAINS` (34,400 rows) or
        :data:`~mcadas.adas.tables.ADAS_GAINS` (103,200 rows), or any other list.
    runs, seed, params, chunk_runs, progress
        As in :func:`simulate_lane_changes` (the progress bar defaults to terminals only).

    Returns
    -------
    ControlTable
        Arrays of shape ``(2, G, 43, 20, 20)``.
    """
    gains = tuple(tuple(float(v) for v in g) for g in gains)
    if not gains or any(len(g) != 3 for g in gains):
        raise InvalidArgumentError("gains must be a non-empty list of (k_far, k_near, k_I) triples")
    G = len(gains)
    lane, _, d, v1, v2 = control_table_keys(1)
    shape = (2, G, D_LC_MAX, N_V, N_V)
    out = {f: np.zeros(shape, dtype=float if f == "crash" else np.int64)
           for f in ("crash", "dx", "vf", "dt", "dx2")}
    bar = _make_progress(progress, G * lane.size, "lane-change table")
    with bar:
        for g, gain in enumerate(gains):    # stream g: C1 rows equal the human table's
            r = simulate_lane_changes(lane, d, v1, v2, gain, runs=runs, seed=seed, stream=g,
                                      params=params, chunk_runs=chunk_runs, progress=bar)
            for f in out:
                out[f][:, g] = getattr(r, f).reshape(2, D_LC_MAX, N_V, N_V)
    return ControlTable(out["crash"], out["dx"], out["vf"], out["dt"], gains=gains, runs=runs,
                        dx2=out["dx2"])


"""Compute the three lookup tables of the driver abstraction (SPEC.md section 3).

* :func:`acc_table`: the human's acceleration choice by time headway (SPEC 3.3), exact.
* :func:`dm_table`: probability of deciding to change lane for the three driver profiles
  (SPEC 3.4), with Gaussian distance-perception noise integrated over 1 m bins.
* :func:`simulated_control_table`: the lane-change table simulated by
  :mod:`mcadas.adas.lanechange`, cached on disk (:mod:`mcadas.adas.cache`).
* :func:`make_tables` / :func:`simulated_tables`: a complete :class:`~mcadas.adas.tables.Tables`.
* :func:`save_tables`: write the three tables in the original CSV format (the published files
  round-trip byte for byte through :func:`~mcadas.adas.tables.load_tables` and this function).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.special import ndtr

from .._atomic import atomic_write_many
from ..errors import InvalidArgumentError, InvalidTypeError
from .lanechange import (SIM_VERSION, LaneChangeParams, round_half_away,
                         simulate_control_table)
from .tables import (ACC_COLUMNS, ADAS_GAINS, CONTROL_COLUMNS, D_LC_MAX, D_MAX, DM_COLUMNS,
                     HUMAN_GAINS, N_V, V_MAX, V_MIN, AccTable, ControlTable, DmTable, Tables)

__all__ = ["DM_ALPHA", "DM_BETA", "DM_SIGMA", "ACC_THRESHOLDS", "ACC_VALUES", "headway_column",
           "acc_table", "dm_lane1", "dm_lane2", "dm_table", "simulated_control_table",
           "make_tables", "simulated_tables", "save_tables", "HUMAN_GAINS", "ADAS_GAINS"]

#: Right -> left (exponential) decision parameter alpha of driver types 1, 2, 3.
DM_ALPHA = (1.0, 0.6, 0.4)
#: Left -> right (logarithmic) decision parameter beta of driver types 1, 2, 3.
DM_BETA = (1000.0, 0.5, 0.01)
#: Distance-perception noise (m) of the decision-making table.
DM_SIGMA = 2.0
#: Time-headway thresholds (s) of the acceleration table and the choices between them.
ACC_THRESHOLDS = (0.2, 0.4, 1.0, 1.75, 2.5)
ACC_VALUES = (-2, -1, 0, 1, 2, 3)


def _grid(d_max=D_MAX):
    d = np.arange(1, d_max + 1)
    v = np.arange(V_MIN, V_MAX + 1)
    return d, v


def headway_column(d, v) -> np.ndarray:
    """``delta_crash = round(d/v, 2)``, rounding exact halves away from zero (as MATLAB).

    Computed in integer arithmetic, so halves such as 0.125 are decided exactly.

    Parameters
    ----------
    d, v : array_like of int
        Gap (m) and speed (m/s), ``v > 0``; ``d >= 0``.

    Returns
    -------
    numpy.ndarray of float

    Examples
    --------
    >>> headway_column([1, 1, 3], [8, 16, 24]).tolist()
    [0.13, 0.06, 0.13]
    """
    d = np.asarray(d, dtype=np.int64)
    v = np.asarray(v, dtype=np.int64)
    if (v <= 0).any() or (d < 0).any():
        raise InvalidArgumentError("headway_column needs d >= 0 and v > 0")
    # round(100 d / v) half up = floor((200 d + v) / (2 v))
    return ((200 * d + v) // (2 * v)) / 100.0


def acc_table(thresholds=ACC_THRESHOLDS, values=ACC_VALUES, *, d_max: int = D_MAX) -> AccTable:
    """The acceleration table (SPEC 3.3): ``a`` as a step function of the headway ``h = d/v``.

    ``a = values[i]`` for ``thresholds[i-1] < h <= thresholds[i]`` (open-ended at both ends).
    The comparison is exact (rational arithmetic on ``d`` and ``v``), not on a rounded ``h``.

    Parameters
    ----------
    thresholds : sequence of float, optional
        Increasing headway thresholds (s); default (0.2, 0.4, 1, 1.75, 2.5).
    values : sequence of int, optional
        ``len(thresholds) + 1`` accelerations; default (-2, -1, 0, 1, 2, 3).
    d_max : int, optional
        Largest gap (80 in the models, whose table layout requires it).

    Returns
    -------
    AccTable
        ``a`` of shape ``(d_max, 20)`` indexed ``[d-1, v-15]``.
    """
    from fractions import Fraction

    thr = [Fraction(str(t)) for t in thresholds]
    if len(values) != len(thr) + 1:
        raise InvalidArgumentError("need len(values) == len(thresholds) + 1")
    if any(b <= a for a, b in zip(thr, thr[1:])):
        raise InvalidArgumentError("thresholds must be strictly increasing")
    d, v = _grid(d_max)
    D, V = np.meshgrid(d, v, indexing="ij")
    # h > t  <=>  d * den > num * v  (exact; thresholds as fractions num/den)
    level = np.zeros(D.shape, dtype=np.int64)
    for t in thr:
        level += (D * t.denominator > t.numerator * V)
    return AccTable(np.asarray(values, dtype=np.int64)[level])


def _profiles(alpha, beta, sigma):
    alpha = np.atleast_1d(np.asarray(alpha, dtype=float))
    beta = np.atleast_1d(np.asarray(beta, dtype=float))
    if alpha.shape != beta.shape or alpha.ndim != 1:
        raise InvalidArgumentError("alpha and beta must be sequences of the same length "
                                   "(one per type)")
    if not (sigma > 0):
        raise InvalidArgumentError("sigma must be positive")
    if (beta <= 0).any():
        raise InvalidArgumentError("beta must be positive")
    return alpha, beta, float(sigma)


def dm_lane1(alpha=DM_ALPHA, sigma=DM_SIGMA, *, d_max: int = D_MAX, rounded: bool = True):
    """Right-lane P_lC (SPEC 3.4) for every profile, gap d = 1..d_max and speed v = 15..34.

    ``P'(d, v) = sum_{x'=1}^{d_max} [Phi((x'+1/2-d)/s) - Phi((x'-1/2-d)/s)] exp(-alpha x'/v)
    + [Phi(-d/s) + 1 - Phi((d_max-d)/s)] exp(-alpha d/v)``.

    Parameters
    ----------
    alpha : sequence of float
        One exponential parameter per driver type.
    sigma : float
        Standard deviation of the perceived distance (m).
    d_max : int, optional
        Grid size (80).
    rounded : bool, optional
        Round to 2 decimals half away from zero (default), as in the published table.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(alpha), d_max, 20)``.
    """
    alpha, _, sigma = _profiles(alpha, np.ones(len(np.atleast_1d(alpha))), sigma)
    d, v = _grid(d_max)
    d = d.astype(float)
    v = v.astype(float)
    xp = d  # the integration grid x' = 1..d_max
    w = ndtr((xp[None, :] + 0.5 - d[:, None]) / sigma) - ndtr((xp[None, :] - 0.5 - d[:, None])
                                                             / sigma)       # (d, x')
    outside = ndtr(-d / sigma) + 1.0 - ndtr((d_max - d) / sigma)            # (d,)
    e_grid = np.exp(-alpha[:, None, None] * xp[None, :, None] / v[None, None, :])  # (T, x', v)
    p = np.einsum("dx,txv->tdv", w, e_grid) + outside[None, :, None] * \
        np.exp(-alpha[:, None, None] * d[None, :, None] / v[None, None, :])
    return round_half_away(p, 2) if rounded else p


def dm_lane2(beta=DM_BETA, *, d_max: int = D_MAX, rounded: bool = True):
    """Left-lane P_lC = ln(beta d + 1) / ln(d_max beta + 1), d = 1..d_max (SPEC 3.4).

    Returns
    -------
    numpy.ndarray
        Shape ``(len(beta), d_max)``.
    """
    beta = np.atleast_1d(np.asarray(beta, dtype=float))
    if (beta <= 0).any():
        raise InvalidArgumentError("beta must be positive")
    d = np.arange(1, d_max + 1, dtype=float)
    p = np.log1p(beta[:, None] * d[None, :]) / np.log1p(d_max * beta[:, None])
    return round_half_away(p, 2) if rounded else p


def dm_table(alpha=DM_ALPHA, beta=DM_BETA, sigma=DM_SIGMA, *, d_max: int = D_MAX) -> DmTable:
    """The decision-making + monitoring table (SPEC 3.4), rounded to 2 decimals.

    Parameters
    ----------
    alpha, beta : sequence of float
        Per-profile parameters; defaults are the paper's aggressive, average, cautious drivers
        (1, 0.6, 0.4) and (1000, 0.5, 0.01).  The models expect three profiles.
    sigma : float
        Distance-perception noise (m), default 2.
    d_max : int, optional
        Largest gap (80).

    Returns
    -------
    DmTable
    """
    alpha, beta, sigma = _profiles(alpha, beta, sigma)
    return DmTable(dm_lane1(alpha, sigma, d_max=d_max), dm_lane2(beta, d_max=d_max))


# ------------------------------------------------------------------ simulated control table
_CONTROL_FIELDS = ("crash", "dx", "vf", "dt", "dx2")


def _control_cache_params(gains, runs, seed, params: LaneChangeParams) -> dict:
    from .lanechange import BLOCK_ROWS

    return {"what": "control_table", "sim_version": SIM_VERSION, "block_rows": BLOCK_ROWS,
            "gains": [list(g) for g in gains], "runs": int(runs), "seed": int(seed),
            "params": params.as_dict(), "numpy_major": int(np.__version__.split(".")[0])}


def simulated_control_table(gains=HUMAN_GAINS, *, runs: int = 100, seed: int = 0,
                            params: LaneChangeParams | None = None, cache_dir=None,
                            use_cache: bool = True, progress=None) -> ControlTable:
    """The simulated lane-change table, from the on-disk cache if it has been made before.

    Parameters
    ----------
    gains : sequence of (k_far, k_near, k_I)
        :data:`HUMAN_GAINS` (one set, 34,400 rows) or :data:`ADAS_GAINS` (three sets).
    runs, seed : int
        Monte-Carlo runs per row and seed.
    params : LaneChangeParams, optional
        Simulation constants.
    cache_dir : path-like, optional
        Cache directory (default: ``$MCADAS_CACHE_DIR``, ``$XDG_CACHE_HOME/mcadas`` or
        ``~/.cache/mcadas``).
    use_cache : bool
        False: simulate and do not touch the cache.
    progress : bool, None or Progress
        Progress bar for the simulation (``None``: on terminals only).

    Returns
    -------
    ControlTable
    """
    from .cache import cached

    gains = tuple(tuple(float(v) for v in g) for g in gains)
    params = params or LaneChangeParams()
    key = _control_cache_params(gains, runs, seed, params)

    def compute():
        ct = simulate_control_table(gains, runs=runs, seed=seed, params=params,
                                    progress=progress)
        return {f: getattr(ct, f) for f in _CONTROL_FIELDS}

    a = cached("control", key, _CONTROL_FIELDS, compute, cache_dir=cache_dir,
               use_cache=use_cache)
    shape = (2, len(gains), D_LC_MAX, N_V, N_V)
    if any(np.shape(a[f]) != shape for f in _CONTROL_FIELDS):   # defensive: stale layout
        a = compute()
    return ControlTable(np.asarray(a["crash"], float), np.asarray(a["dx"], np.int64),
                        np.asarray(a["vf"], np.int64), np.asarray(a["dt"], np.int64),
                        gains=gains, runs=int(runs), dx2=np.asarray(a["dx2"], np.int64))


def make_tables(control: ControlTable, *, alpha=DM_ALPHA, beta=DM_BETA, sigma=DM_SIGMA,
                acc_thresholds=ACC_THRESHOLDS, acc_values=ACC_VALUES,
                source: str = "mcadas") -> Tables:
    """Combine a lane-change table with freshly computed acceleration and dm tables.

    Parameters
    ----------
    control : ControlTable
        Loaded (:func:`~mcadas.adas.tables.load_control_table`) or simulated.
    alpha, beta, sigma
        Driver profiles of the dm table (see :func:`dm_table`).
    acc_thresholds, acc_values
        Headway rule of the acceleration table (see :func:`acc_table`).
    source : str
        Recorded in :attr:`Tables.source`.

    Returns
    -------
    Tables
    """
    if not isinstance(control, ControlTable):
        raise InvalidTypeError("control must be a ControlTable")
    return Tables(control, acc_table(acc_thresholds, acc_values), dm_table(alpha, beta, sigma),
                  source=source)


def simulated_tables(*, runs: int = 100, seed: int = 0, gains=HUMAN_GAINS,
                     cache_dir=None, progress=None, params: LaneChangeParams | None = None,
                     use_cache: bool = True, alpha=DM_ALPHA, beta=DM_BETA,
                     sigma=DM_SIGMA) -> Tables:
    """mcadas's own tables: the simulated (cached) lane-change table plus acc and dm tables.

    This is what mcadas uses when no ``--tables`` directory is given: the lane-change table is
    simulated on first use (a few seconds for the human table) and then read from the cache.

    Parameters
    ----------
    runs, seed, gains, params
        Lane-change simulation (see :func:`simulated_control_table`); ``gains`` is
        :data:`HUMAN_GAINS` for the human DTMC or :data:`ADAS_GAINS` for the ADAS MDP.
    cache_dir, use_cache
        Cache location and switch.
    progress : bool, None or Progress
        Progress bar while simulating.
    alpha, beta, sigma
        Driver profiles of the dm table.

    Returns
    -------
    Tables
    """
    ct = simulated_control_table(gains, runs=runs, seed=seed, params=params,
                                 cache_dir=cache_dir, use_cache=use_cache, progress=progress)
    return make_tables(ct, alpha=alpha, beta=beta, sigma=sigma,
                       source=f"mcadas-simulated(runs={runs}, seed={seed}, "
                              f"gain_sets={len(ct.gains)})")


# ----------------------------------------------------------------------------- CSV writing
def _fmt(a) -> np.ndarray:
    """Shortest MATLAB-like text of numbers: integers without a dot, others with %.15g."""
    a = np.asarray(a, dtype=float).ravel()
    out = np.empty(a.shape, dtype=object)
    integral = a == np.round(a)
    out[integral] = [str(int(v)) for v in a[integral]]
    out[~integral] = [format(v, ".15g") for v in a[~integral]]
    return out


def _csv_text(columns, cols) -> str:
    body = np.stack([_fmt(c) for c in cols], axis=1)
    text = ",".join(columns) + "\n" + "".join(",".join(r) + "\n" for r in body.tolist())
    return text


def save_tables(tables: Tables, directory) -> Path:
    """Write ``control_table.csv``, ``acc_table.csv``, ``dm_table.csv`` in the original format.

    Row order, columns and number formatting follow the published files, so
    ``save_tables(load_tables(d), out)`` reproduces them byte for byte.  ``delta_crash`` is
    recomputed from ``d/v``; a missing ``delta_x2`` column is recomputed from its definition
    (SPEC 3.1).

    Parameters
    ----------
    tables : Tables
    directory : path-like
        Created if needed.

    Returns
    -------
    pathlib.Path
        The directory.
    """
    directory = Path(directory)
    ct, acc, dm = tables.control, tables.acc, tables.dm
    G = ct.n_gains
    if ct.crash.shape != (2, G, D_LC_MAX, N_V, N_V):
        raise InvalidArgumentError(f"control table arrays have shape {ct.crash.shape}, expected "
                                   f"{(2, G, D_LC_MAX, N_V, N_V)}")
    # file order: o_lane, vi2, vi1, d, gain (fastest) -> transpose [lane, gain, d, vi1, vi2]
    order = (0, 4, 3, 2, 1)

    def col(a):
        return np.asarray(a).transpose(order).ravel()

    lane, vi2, vi1, d, _ = (a.ravel() for a in np.meshgrid(
        np.arange(1, 3), np.arange(V_MIN, V_MAX + 1), np.arange(V_MIN, V_MAX + 1),
        np.arange(1, D_LC_MAX + 1), np.arange(G), indexing="ij"))
    dt = col(ct.dt)
    if ct.dx2 is not None:
        dx2 = col(ct.dx2)
    else:
        dx2 = np.where(lane == 1, round_half_away(vi2 * dt - d), vi2 * dt)
    crash = round_half_away(col(ct.crash), 10)   # clean binary noise such as 0.07000000001
    files = {"control_table.csv": _csv_text(CONTROL_COLUMNS, [lane, d, vi1, vi2, crash,
                                                              col(ct.dx), col(ct.vf), dx2, dt])}

    if acc.a.shape != (D_MAX, N_V) or dm.lane1.shape != (3, D_MAX, N_V) or \
            dm.lane2.shape != (3, D_MAX):
        raise InvalidArgumentError("acc/dm tables must have the published layout (80 gaps, "
                                   "3 profiles)")
    D, V = (a.ravel() for a in np.meshgrid(np.arange(1, D_MAX + 1), np.arange(V_MIN, V_MAX + 1),
                                           indexing="ij"))
    files["acc_table.csv"] = _csv_text(ACC_COLUMNS,
                                       [D, V, headway_column(D, V), acc.a.ravel()])

    t1, d1, v1 = (a.ravel() for a in np.meshgrid(np.arange(1, 4), np.arange(1, D_MAX + 1),
                                                 np.arange(V_MIN, V_MAX + 1), indexing="ij"))
    t2, d2 = (a.ravel() for a in np.meshgrid(np.arange(1, 4), np.arange(1, D_MAX + 1),
                                             indexing="ij"))
    p = np.concatenate([dm.lane1.ravel(), dm.lane2.ravel()])
    p = round_half_away(p, 10)
    files["dm_table.csv"] = _csv_text(DM_COLUMNS, [
        np.r_[np.ones_like(t1), np.full_like(t2, 2)], np.r_[t1, t2], np.r_[d1, d2],
        np.r_[v1, np.full_like(d2, -1)], np.r_[headway_column(d1, v1), np.zeros(d2.size)],
        p, round_half_away(1.0 - p, 10)])
    # all three files or none (one writer for the package; permissions follow the umask)
    atomic_write_many([(directory / name, text) for name, text in files.items()], mkdir=True)
    return directory

"""Figures of sampled runs (the paper's example-run figure, Fig. 4).

matplotlib is an optional extra (``pip install mcadas[plot]``) and is imported only inside the
functions here; without it they raise :class:`PlotUnavailable` (a :class:`~mcadas.errors.UserError`
with a one-line message).  The figures are drawn on a bare :class:`matplotlib.figure.Figure`
with the Agg canvas, so nothing touches pyplot's global state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_write
from ..errors import UserError

__all__ = ["PlotUnavailable", "have_matplotlib", "plot_runs", "save_figure", "LANE_Y", "LANE_WIDTH"]

#: lane centres (m): lane 1 = right, lane 2 = left (SPEC.md section 2.1)
LANE_Y = {1: 1.85, 2: 5.55}
LANE_WIDTH = 3.7
CAR_LENGTH, CAR_WIDTH = 4.5, 1.8
_EGO, _LEAD, _CRASH = "#1f77b4", "#7f7f7f", "#d62728"
#: height of a drawn car and its offset from the lane centre (ego up, lead car down)
_BAND, _BAND_OFFSET = 1.15, 0.72


class PlotUnavailable(UserError, ImportError):
    """matplotlib is not installed."""


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def save_figure(fig, path, *, mkdir: bool = False, **kw) -> Path:
    """Write a matplotlib figure atomically (the format from the suffix: .png, .pdf, .svg ...).

    A failure while drawing leaves no partial image and no temporary file behind.  A missing
    directory is an error unless ``mkdir``.
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **kw), mkdir=mkdir)
    return path


def _mpl():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch, Rectangle
    except ImportError:
        raise PlotUnavailable("matplotlib is not installed; install it with "
                              "pip install 'mcadas[plot]' to draw figures") from None
    return Figure, FigureCanvasAgg, Rectangle, Line2D, Patch


def _keyframes(traj: dict) -> dict:
    """One point per change of (t, x, lane) along a trajectory, plus the crash flag."""
    t, x, lane = (np.asarray(traj[k]) for k in ("t", "x", "lane"))
    crashed = np.asarray(traj.get("crashed", np.zeros(t.size, bool)), bool)
    lc = np.asarray(traj.get("lC", np.zeros(t.size, bool)), bool)
    key = np.stack([t, x, lane], axis=1)
    keep = np.ones(t.size, bool)
    keep[1:] = (key[1:] != key[:-1]).any(axis=1)
    keep[-1] = True
    # a crash right after a state with a pending lane change happened during the manoeuvre
    first_crash = int(np.argmax(crashed)) if crashed.any() else -1
    in_lc = bool(first_crash > 0 and lc[first_crash - 1])
    return {"t": t[keep], "x": x[keep], "lane": lane[keep], "crashed": crashed[keep],
            "crash_in_lane_change": in_lc}


def _spread(x, min_gap: float) -> list[int]:
    """Indices of ``x`` (increasing positions) to label so that no two labels are closer than
    ``min_gap``; the last position is always labelled (it is where the run ends)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return []
    keep = [x.size - 1]
    for j in range(x.size - 2, -1, -1):          # from the end backwards
        if x[keep[-1]] - x[j] >= min_gap:
            keep.append(j)
    return keep[::-1]


def plot_runs(panels, scenario, *, path=None, title: str | None = None, dpi: int = 120):
    """Draw runs on a two-lane road, one panel per run: both cars at every model time step.

    Parameters
    ----------
    panels : sequence of (str, dict)
        ``(caption, trajectory)`` pairs; a trajectory is :meth:`Runs.trajectory` (arrays
        ``t``, ``x``, ``lane``, ``crashed``).
    scenario : Scenario
        For the lead car (``x1 + v1 t`` in the right lane) and the road length.
    path : str or Path, optional
        Write the figure there (PNG by the suffix; other matplotlib formats work too).
    title : str, optional
        Figure title (default: the scenario).

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Older positions are faded.  The ego car is drawn in the upper half of its lane with its
    times above, the lead car in the lower half of the right lane with its times (at the same
    instants) below, so neither hides the other; labels closer than their width are thinned.
    A crash is marked with a red star (and the star is in the legend only if a run crashed).  Lane changes appear as slanted segments: the model
    jumps from the start to the end of a manoeuvre (4-6 s).
    """
    Figure, FigureCanvasAgg, Rectangle, Line2D, Patch = _mpl()
    panels = list(panels)
    if not panels:
        raise UserError("nothing to plot: no runs given")
    k = len(panels)
    fig = Figure(figsize=(12, 1.2 + 2.3 * k), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    L = scenario.length
    frames = [_keyframes(tr) for _, tr in panels]
    x_hi = max(max(int(f["x"].max()), int(scenario.lead_position(f["t"].max())))
               for f in frames)
    x_hi = min(max(x_hi, 50) + 15, L + 60)
    any_crash = False
    for ax, (caption, _), f in zip(axes, panels, frames):
        # road
        ax.axhspan(0, 2 * LANE_WIDTH, color="#eeeeee", zorder=0)
        ax.axhline(0, color="k", lw=1.2)
        ax.axhline(2 * LANE_WIDTH, color="k", lw=1.2)
        ax.axhline(LANE_WIDTH, color="k", lw=0.8, ls=(0, (8, 8)))
        if L <= x_hi:
            ax.axvline(L, color="#2ca02c", lw=1.5, ls="--", zorder=1)
            ax.text(L, 2 * LANE_WIDTH + 0.3, f" end of road (x = {L} m)", color="#2ca02c",
                    fontsize=8, va="bottom", ha="right")
        n = f["t"].size
        alpha = np.linspace(0.15, 1.0, n) if n > 1 else np.ones(1)
        # the lead car drives in the lower half of the right lane, the ego car in the upper
        # half of its lane, so the lead car's positions never hide the ego car's later ones
        lead_t = np.arange(int(f["t"].max()) + 1)
        lead_x = scenario.lead_position(lead_t)
        la = np.linspace(0.15, 1.0, lead_t.size) if lead_t.size > 1 else np.ones(1)
        lead_y = LANE_Y[1] - _BAND_OFFSET
        for xi, a in zip(lead_x, la):
            ax.add_patch(Rectangle((xi - CAR_LENGTH, lead_y - _BAND / 2), CAR_LENGTH, _BAND,
                                   color=_LEAD, alpha=float(a), lw=0, zorder=2))
        # ego car: path and rectangles
        ys = np.array([LANE_Y[int(l_)] + _BAND_OFFSET for l_ in f["lane"]])
        ax.plot(f["x"], ys, color=_EGO, lw=1, alpha=0.6, zorder=3)
        for xi, yi, a in zip(f["x"], ys, alpha):
            ax.add_patch(Rectangle((xi - CAR_LENGTH, yi - _BAND / 2), CAR_LENGTH, _BAND,
                                   color=_EGO, alpha=float(a), lw=0, zorder=4))
        # time labels: ego above its boxes, lead car below its boxes, at the same times, and
        # never two labels closer than a label's width (the last one is always kept)
        min_gap = (x_hi + 10) / 45.0
        for j in _spread(f["x"] - CAR_LENGTH / 2, min_gap):
            ax.text(f["x"][j] - CAR_LENGTH / 2, ys[j] + _BAND / 2 + 0.12,
                    f"{int(f['t'][j])}", fontsize=6.5, ha="center", va="bottom", color=_EGO)
        ego_times = {int(t) for t in f["t"]}
        shown = np.array([t for t in lead_t if t in ego_times], dtype=int)
        for j in _spread(scenario.lead_position(shown) - CAR_LENGTH / 2, min_gap):
            t = int(shown[j])
            ax.text(float(scenario.lead_position(t)) - CAR_LENGTH / 2,
                    lead_y - _BAND / 2 - 0.12, f"{t}", fontsize=6.5, ha="center", va="top",
                    color="#555555")
        crashed = bool(f["crashed"][-1])
        if crashed:
            any_crash = True
            ax.plot([f["x"][-1]], [ys[-1]], marker="*", ms=16, color=_CRASH, mec="k",
                    mew=0.6, zorder=6, ls="none")
            how = "during the lane change" if f["crash_in_lane_change"] else "behind the lead car"
            text = (f"crash {how} (started at t = {int(f['t'][-1])} s, x = {int(f['x'][-1])} m)"
                    if f["crash_in_lane_change"] else
                    f"crash {how} at t = {int(f['t'][-1])} s, x = {int(f['x'][-1])} m")
            # beside the star, clear of it: the text starts a star's width to the right and
            # sits in the empty lane above (or below, when the crash is in the left lane)
            up = int(f["lane"][-1]) == 1
            ax.annotate(text, (f["x"][-1], ys[-1]), xytext=(16, 22 if up else -22),
                        textcoords="offset points", ha="left", va="bottom" if up else "top",
                        color=_CRASH, fontsize=9, fontweight="bold", zorder=7,
                        arrowprops={"arrowstyle": "-", "color": _CRASH, "lw": 0.8,
                                    "shrinkA": 0, "shrinkB": 7})
        outcome = ("crashed" if crashed else
                   (f"reached x = {L} m" if int(f["x"].max()) >= L else
                    f"stopped at t = {int(f['t'][-1])} s"))
        ax.set_title(f"{caption}: {outcome}", fontsize=10, loc="left")
        ax.set_ylim(-0.6, 2 * LANE_WIDTH + 1.3)
        ax.set_yticks([LANE_Y[1], LANE_Y[2]], ["right lane", "left lane"])
        ax.set_ylabel("lane", fontsize=9)
    axes[-1].set_xlim(-10, x_hi)
    axes[-1].set_xlabel("longitudinal position x (m); small numbers: time t (s) of each "
                        "position (ego car above, lead car below)")
    handles = [Patch(color=_EGO, label="ego car (older positions faded)"),
               Patch(color=_LEAD, label=f"lead car ({scenario.v1} m/s, right lane)")]
    if any_crash:
        handles.append(Line2D([], [], marker="*", color=_CRASH, mec="k", ls="none", ms=12,
                              label="crash"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9,
               frameon=False)
    fig.suptitle(title or (f"Example runs, {scenario.driver_name} driver, v0 = {scenario.v0} "
                           f"m/s, lead car at x1 = {scenario.x1} m driving {scenario.v1} m/s"),
                 fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig

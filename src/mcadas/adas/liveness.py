"""Case Study 2: what should the ADAS optimise for liveness?

Four notions of "arriving in time" (deadline ``T`` s, road length ``L``), for one scenario:

``human conditional``
    The human chain's ``P=? [F (x=L & t<T) || F x=L]``: on time, given arrival.
``zeta``
    What the original code reported for the ADAS (SPEC.md 7.1):
    ``zeta(T) = Pmax[F (x=L & t<T)] / (1 - Pmin[F crash])``, capped at 1.  The two numbers come
    from two different policies, so zeta is only a lower bound on the best conditional value.
``conditional optimum``
    ``Pmax=? [F (x=L & t<T) || F x=L]`` on the ADAS MDP: the best conditional value over all
    policies (mcadas's conditional MDP engine), with the arrival and crash probabilities of
    the policy that attains it.  It may buy a high ratio by arriving *less often*.
``safest-then-fastest``
    ``multilex(Pmin=? [F crash], Pmax=? [F x=L & t<T])``: among the safest policies, the one
    arriving in time most often; reported as its own conditional value (on time given
    arrival, re-checked on its induced chain) next to its unconditional liveness.

Also the paper's formula ``Pmax=? [!crash U (x=L & t<=T)]`` and the crash probability of its
policy.  :func:`liveness_row` computes one scenario, :func:`study` many (the 48 box-plot
scenarios of the paper by default), :func:`summary_lines` the findings and
:func:`plot_liveness_boxes` the box plot per ``T``.
"""

from __future__ import annotations

import csv
import math
import time
from importlib import resources

import numpy as np

from ..errors import UndefinedError
from .assist import build_adas_mdp
from .driver import build_human_dtmc
from .scenario import Scenario

__all__ = [
    "FIELDS",
    "KINDS",
    "box_plot_scenarios",
    "liveness_row",
    "plot_liveness_boxes",
    "study",
    "summary_lines",
]

#: the four boxes of the Case Study 2 plot (key in a row, label)
KINDS = (("human_conditional", "human, conditional"),
         ("zeta", "ADAS, zeta(T) (original code)"),
         ("conditional_optimum", "ADAS, true conditional optimum"),
         ("safest_conditional", "ADAS, safest-then-fastest (conditional)"))

#: the columns of a row
FIELDS = ("driver", "v0", "v1", "x1", "T", "human_conditional", "pmin_crash",
          "pmax_liveness", "zeta", "conditional_optimum", "conditional_arrival",
          "conditional_crash", "safest_liveness", "safest_crash", "safest_arrival",
          "safest_conditional", "paper_liveness", "paper_crash", "seconds")


def _api():
    from .. import api

    return api


def box_plot_scenarios(drivers=(1, 2, 3)) -> list[Scenario]:
    """The paper's 48 box-plot scenarios (SPEC.md 7.4) for each driver type."""
    text = resources.files("mcadas").joinpath("data/box_plot_scenarios.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    return [Scenario(d, int(r["v0"]), int(r["v1"]), int(r["x1"])) for d in drivers
            for r in rows]


def _value(api, model, prop, **kw):
    try:
        return api.check(model, prop, **kw)
    except UndefinedError:
        return None


def _policy_numbers(api, model, result, L, T):
    """(crash, arrival, on time given arrival) under the result's scheduler, re-checked on
    the chain it induces: three reachability probabilities in one batched pass (on time
    implies arrival, so on time given arrival is their ratio)."""
    d = model.induced_dtmc(result.scheduler)
    crash, arrival, on_time = (float(r.value) for r in api.check_many(
        d, ["P=? [F crash]", f"P=? [F x={L}]", f"P=? [F x={L} & t<{T}]"]))
    return crash, arrival, (on_time / arrival if arrival > 0 else math.nan)


def liveness_row(scenario: Scenario, tables, T: int, *, human_tables=None, model=None,
                 human_model=None, env=None) -> dict:
    """The four liveness notions (and the paper's formula) for one scenario and deadline."""
    api = _api()
    t0 = time.perf_counter()
    L = scenario.length
    if model is None:
        model = build_adas_mdp(scenario, tables)
    if human_model is None:
        human_model = build_human_dtmc(scenario, human_tables if human_tables is not None
                                       else tables)
    h = _value(api, human_model, f"P=? [F (x={L} & t<{T}) || F x={L}]", env=env)
    hv = math.nan if h is None or math.isnan(float(h.value)) else float(h.value)
    # one batched pass for the two Pmax (with Pmax [F x=L]) builds the model's layer plan,
    # which Pmin and the conditional and lexicographic queries below share (and every T)
    pmin_r, pmax_r, _ = api.check_many(model, ["Pmin=? [F crash]", f"Pmax=? [F x={L} & t<{T}]",
                                               f"Pmax=? [F x={L}]"], env=env)
    pmin, pmax = float(pmin_r.value), float(pmax_r.value)
    zeta = min(pmax / (1 - pmin), 1.0) if pmin < 1 else math.nan
    c = _value(api, model, f"Pmax=? [F (x={L} & t<{T}) || F x={L}]", env=env, scheduler=True)
    if c is None:
        cv = ca = cc = math.nan
    else:
        cv = float(c.value)
        cc, ca, _ = _policy_numbers(api, model, c, L, T)
    lx = api.check(model, f"multilex(Pmin=? [F crash], Pmax=? [F x={L} & t<{T}])", env=env,
                   scheduler=True)
    sc, sa, scond = _policy_numbers(api, model, lx, L, T)
    p = api.check(model, f"Pmax=? [!crash U (x={L} & t<={T})]", env=env, scheduler=True)
    pc, _, _ = _policy_numbers(api, model, p, L, T)
    return {"driver": scenario.driver, "v0": scenario.v0, "v1": scenario.v1,
            "x1": scenario.x1, "T": T, "human_conditional": hv, "pmin_crash": pmin,
            "pmax_liveness": pmax, "zeta": zeta, "conditional_optimum": cv,
            "conditional_arrival": ca, "conditional_crash": cc,
            "safest_liveness": float(lx.value), "safest_crash": sc, "safest_arrival": sa,
            "safest_conditional": scond, "paper_liveness": float(p.value), "paper_crash": pc,
            "seconds": time.perf_counter() - t0}


def study(scenarios, tables, Ts=(21,), *, human_tables=None, env=None, progress=None,
          label: str = "case study 2", workers: int | None = 1):
    """:func:`liveness_row` for every scenario and deadline (each model built once, its layer
    plan shared by every query and deadline).  ``progress`` as in
    :class:`mcadas.progress.Progress` (a bar on a terminal, a line about every 10 s
    elsewhere), one step per scenario, named ``label``.  ``workers``: local worker
    processes (``None``: the number of cores; default 1, this process); the rows come in
    the order of ``scenarios`` whatever the workers."""
    import os

    from ..progress import Progress

    scenarios = list(scenarios)
    Ts = tuple(Ts)
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        from ..errors import InvalidArgumentError
        raise InvalidArgumentError(f"workers must be >= 1, got {workers}", parameter="workers")
    n = min(n, len(scenarios))
    done: dict[int, list[dict]] = {}
    with Progress(len(scenarios), label, mode=progress, unit="scenarios") as bar:
        if n <= 1:
            for i, sc in enumerate(scenarios):
                done[i] = _study_one(sc, tables, Ts, human_tables, env)
                bar.update(1)
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=n, initializer=_init_worker,
                                     initargs=(tables, human_tables)) as pool:
                futs = {pool.submit(_study_in_worker, sc, Ts, env): i
                        for i, sc in enumerate(scenarios)}
                try:
                    for fut in as_completed(futs):
                        done[futs[fut]] = fut.result()
                        bar.update(1)
                except BaseException:
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    return [r for i in sorted(done) for r in done[i]]


_WORKER: dict = {}


def _init_worker(tables, human_tables) -> None:
    """Worker initializer: the tables arrive once per worker process."""
    from .executors import _die_with_parent, _tune_allocator

    _die_with_parent()
    _tune_allocator()
    _WORKER["tables"], _WORKER["human"] = tables, human_tables


def _study_in_worker(sc, Ts, env) -> list[dict]:
    return _study_one(sc, _WORKER["tables"], Ts, _WORKER["human"], env)


def _study_one(sc, tables, Ts, human_tables, env) -> list[dict]:
    """The rows of one scenario (one ADAS MDP and one human chain, every deadline)."""
    model = build_adas_mdp(sc, tables)
    hm = build_human_dtmc(sc, human_tables if human_tables is not None else tables)
    return [liveness_row(sc, tables, T, model=model, human_model=hm, env=env) for T in Ts]


def _finite(rows, key):
    return np.array([r[key] for r in rows if not math.isnan(r[key])], float)


def summary_lines(rows, T: int) -> list[str]:
    """Markdown lines: how far zeta(T) is from the true conditional optimum, and the extra
    crash risk of the conditional-optimal policies, over ``rows`` with deadline ``T``."""
    rs = [r for r in rows if r["T"] == T]
    both = [r for r in rs if not (math.isnan(r["zeta"]) or math.isnan(r["conditional_optimum"]))]
    out = [f"Case Study 2 (deadline T = {T}, {len(rs)} scenario runs):"]
    if both:
        gap = np.array([r["conditional_optimum"] - r["zeta"] for r in both])
        out.append(f"- zeta(T) vs the true conditional optimum ({len(both)} runs where both "
                   f"are defined): below it by {gap.mean():.3f} on average, by up to "
                   f"{gap.max():.3f}; equal (within 1e-6) in {int((gap <= 1e-6).sum())}; "
                   f"never above it (min gap {gap.min():.2e})")
    cr = [r for r in rs if not math.isnan(r["conditional_crash"])]
    if cr:
        extra = np.array([r["conditional_crash"] - r["pmin_crash"] for r in cr])
        arr = np.array([r["conditional_arrival"] - (1 - r["pmin_crash"]) for r in cr])
        out.append(f"- extra crash risk of the conditional-optimal policies over the safest: "
                   f"{extra.mean():.3f} on average, up to {extra.max():.3f} "
                   f"({int((extra > 1e-6).sum())} of {len(cr)} runs take more risk); their "
                   f"arrival probability differs from the safest policy's by "
                   f"{arr.mean():+.3f} on average")
    sf = [r for r in rs if not math.isnan(r["safest_conditional"])]
    if sf:
        d = np.array([r["safest_crash"] - r["pmin_crash"] for r in sf])
        out.append(f"- safest-then-fastest policies: crash probability equal to the minimum "
                   f"(largest difference {np.abs(d).max():.1e}); conditional liveness "
                   f"{np.mean([r['safest_conditional'] for r in sf]):.3f} on average vs "
                   f"{np.mean([r['conditional_optimum'] for r in both]) if both else math.nan:.3f}"
                   f" for the conditional optimum")
    pc = [r for r in rs if not math.isnan(r["paper_crash"])]
    if pc:
        extra = np.array([r["paper_crash"] - r["pmin_crash"] for r in pc])
        out.append(f"- the paper's Pmax [!crash U (x=L & t<=T)] policies: extra crash risk "
                   f"{extra.mean():.3f} on average, up to {extra.max():.3f}")
    return out


def write_csv(rows, path) -> None:
    """The rows as CSV (columns :data:`FIELDS`), written atomically."""
    import io
    from pathlib import Path

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{r[k]:.10g}" if isinstance(r[k], float) else r[k]) for k in FIELDS})
    from .._atomic import atomic_write

    atomic_write(Path(path), buf.getvalue())


#: the crash probabilities of the policies (key in a row, label)
CRASH_KINDS = (("pmin_crash", "safest = safest-\nthen-fastest"),
               ("conditional_crash", "conditional-\noptimal policy"),
               ("paper_crash", "paper's formula\n(!crash U ...)"))

#: short box labels of :data:`KINDS` (the figure's x axis)
_SHORT = {"human_conditional": "human\nconditional",
          "zeta": "ADAS zeta(T)\n(original code)",
          "conditional_optimum": "ADAS true\nconditional\noptimum",
          "safest_conditional": "ADAS safest-\nthen-fastest"}


def plot_liveness_boxes(rows, output=None, *, Ts=None):
    """Per deadline T two panels: the four liveness notions of :data:`KINDS` (on time given
    arrival) and the crash probability of the policies behind them (:data:`CRASH_KINDS`, on
    the runs where all three are defined); each box says how many runs it has (undefined
    values are left out).  matplotlib,
    imported here.  Returns the figure."""
    from .figures import _pyplot, _save

    plt = _pyplot()
    Ts = sorted({r["T"] for r in rows}) if Ts is None else list(Ts)
    fig, axes = plt.subplots(1, 2 * len(Ts), figsize=(10.5 * len(Ts), 5.2), squeeze=False,
                             gridspec_kw={"width_ratios": [4, 3] * len(Ts)})
    for j, T in enumerate(Ts):
        rs = [r for r in rows if r["T"] == T]
        for ax, kinds, labels, ylabel, title in (
                (axes[0][2 * j], [k for k, _ in KINDS], [_SHORT[k] for k, _ in KINDS],
                 "P(on time | arrival)", f"liveness, T = {T} s"),
                (axes[0][2 * j + 1], [k for k, _ in CRASH_KINDS],
                 [lab for _, lab in CRASH_KINDS], "P(crash) under the policy",
                 f"crash risk of the policies, T = {T} s")):
            sub = rs if kinds[0] == KINDS[0][0] else \
                [r for r in rs if all(not math.isnan(r[k]) for k in kinds)]   # same runs
            data = [_finite(sub, k) for k in kinds]
            ax.boxplot(data, whis=1.5, showmeans=True,
                       meanprops={"marker": "^", "markerfacecolor": "tab:green",
                                  "markeredgecolor": "tab:green", "markersize": 6})
            ax.set_xticks(range(1, len(kinds) + 1))
            ax.set_xticklabels([f"{lab}\n(n={d.size})" for lab, d in zip(labels, data)],
                               fontsize=8)
            ax.set_ylim(-0.05, 1.05)
            ax.set_ylabel(ylabel)
            ax.set_title(title, fontsize=10)
            ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Case Study 2: liveness notions and their crash risk over "
                 f"{len({(r['driver'], r['v0'], r['v1'], r['x1']) for r in rows})} scenario "
                 f"runs (box: quartiles, line: median, triangle: mean)", fontsize=11)
    fig.tight_layout()
    if output is not None:
        _save(fig, output, plt)
    return fig

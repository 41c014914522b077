"""Robust verification speed (issue 14).

1. Robust Bellman steps (controller min over rows, nature max over each row's interval
   polytope) against nominal Bellman steps (sparse product + min per state) on the same
   matrix: the headline ADAS interval MDP, and a synthetic interval MDP in which every row is
   an interval row (3 successors each, the worst case).  Three robust numbers: a fresh greedy
   step (sorting every row), a step through the cached resolution on an unchanged vector (the
   order check and one sparse product), and the mean cost per iteration of 100 iterations
   x <- step(x) from a target indicator (what value iteration does: orders change early and
   settle), the last against 100 nominal iterations (best of 3 alternating runs).  Then the
   amortised steps (``stale=True``: the resolution's
   check only every few steps, what the solver's lower iterate of a maximising nature does)
   with how far they lag the exact iterate after the 100 iterations, and the whole robust
   solve of ``Pminmax [phi U target]`` with and without them (time of the iteration phase
   per iteration against one nominal iteration, measured alternately: the target, <= 3x,
   is on this number).  Section 1 measures CPU time (process time),
   not wall time.  The script runs against older code too (``PYTHONPATH=<old>/src``): the
   lines it cannot measure there are left out, for before/after runs.
2. The headline robust synthesis, ``robust_synthesize`` (what ``mcadas adas synthesize
   --confidence 0.95`` computes: nominal optimum, the robust policy's worst case, the nominal
   policy's worst case, the best case) against the nominal ``synthesize`` of the same scenario,
   cold (the first call in a fresh process, after the imports) and warm (best of 5 in one
   process), as ratios measured in the same run; then the interval ADAS MDP build and its
   Pminmax check timed separately.
3. The largest case of SPEC.md section 9: (3,21,19,68), 448,145 states nominally: the
   interval MDP's build and Pminmax check, the nominal build and check, and the whole
   ``robust_synthesize`` (CPU and wall time).

Run: ``PYTHONPATH=src python benchmarks/bench_robust.py [--quick]`` (``--quick`` skips 3).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from _common import DEFAULT_TABLES

import mcadas
from mcadas.adas import Scenario, load_tables
from mcadas.adas.robust import interval_adas_mdp
from mcadas.engine.robust import RobustBellman
from mcadas.engine.system import Bellman, make_system
from mcadas.models import IntervalMdp


def _iterate(step, x0, target, iters):
    t0 = time.process_time()
    x = x0
    for _ in range(iters):
        x = step(x)
        x[target] = 1.0
    return (time.process_time() - t0) / iters


def _cpu_best_of(fn, repeat):
    """Best CPU time of ``repeat`` calls (process time: on a shared, loaded machine the wall
    time of a 20 ms call is mostly waiting for a core, while a 1 ms call often runs
    undisturbed, which biases wall-clock ratios against the longer call)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best, None


def step_ratio(imdp, label, repeat=20, iters=100):
    n = imdp.n_states
    rows = np.arange(imdp.n_choices)
    rng = np.random.default_rng(0)
    x = rng.random(n)
    robust = RobustBellman(imdp, rows, "max", "min")
    nominal = Bellman(make_system(imdp.nominal(), np.ones(n, bool), np.zeros(n)), "min")
    t_nom, _ = _cpu_best_of(lambda: nominal(x), repeat)
    t_rob, _ = _cpu_best_of(lambda: robust(x), repeat)
    robust(x, "stable")
    t_cached, _ = _cpu_best_of(lambda: robust(x, "stable"), repeat)
    target = rng.random(n) < 0.01
    x0 = target.astype(float)
    # alternating runs, best of 3 each (the machine is shared: a single run of each moves
    # by 2x with the load); every robust run starts a new slot, so its cost is included
    import inspect
    # (the code of earlier commits, for before/after runs, has no stale steps)
    has_stale = "stale" in inspect.signature(robust.__call__).parameters
    it_nom = it_rob = it_fresh = it_stale = float("inf")
    for rep in range(3):
        it_nom = min(it_nom, _iterate(nominal, x0.copy(), target, iters))
        it_rob = min(it_rob, _iterate(lambda y: robust(y, f"iterate{rep}"), x0.copy(), target,
                                      iters))
        if has_stale:
            it_stale = min(it_stale, _iterate(lambda y: robust(y, f"stale{rep}", stale=True),
                                              x0.copy(), target, iters))
        if rep == 0:
            it_fresh = _iterate(robust, x0.copy(), target, iters)
    # how far the amortised iterate lags behind the exact one after the same iterations
    # (both from the target indicator: a maximising nature, so the amortised one is lower)
    xe, xs = x0.copy(), x0.copy()
    for _ in range(iters if has_stale else 0):
        xe = robust(xe, "lag_exact")
        xe[target] = 1.0
        xs = robust(xs, "lag_stale", stale=True)
        xs[target] = 1.0
    lag = float(np.max(xe - xs))
    print(f"{label}: {n} states, {imdp.n_choices} rows ({robust.n_interval_rows} interval "
          f"rows), {imdp.n_transitions} transitions")
    print(f"  nominal Bellman step {t_nom * 1e3:8.2f} ms   fresh robust step "
          f"{t_rob * 1e3:8.2f} ms ({t_rob / t_nom:.2f}x)   cached, same vector "
          f"{t_cached * 1e3:8.2f} ms ({t_cached / t_nom:.2f}x)")
    print(f"  {iters} iterations: nominal {it_nom * 1e3:8.2f} ms/it   robust exact "
          f"{it_rob * 1e3:8.2f} ms/it   ratio {it_rob / it_nom:.2f}x (cached exact steps: "
          f"the certification's, a minimising nature's lower iterate)   "
          f"(fresh greedy every step: {it_fresh * 1e3:.2f} ms/it, {it_fresh / it_nom:.2f}x)")
    if has_stale:
        print(f"  amortised (stale=True, the lower iterate of a maximising nature in the solver): "
              f"{it_stale * 1e3:8.2f} ms/it   ratio {it_stale / it_nom:.2f}x   "
              f"(lags the exact iterate by at most {lag:.2e} after {iters} iterations)")
    return it_rob / it_nom


def solve_ratio(imdp, label, repeat=3, nature="max", variants=(False, True),
                toggle="_AMORTISE"):
    """The robust reachability solve (interval iteration, robust steps on both sides, then
    the exact certification) with the amortised lower iterate and without it (the exact
    cached steps on both sides; iterations of both sides are counted once).  The cost per
    iteration counts the whole iteration phase (robust steps, checks and repairs, tests,
    certification, bookkeeping: everything after the graph precomputations), in CPU time,
    against one nominal iteration ``x <- step(x)`` on the same matrix (100 of them per
    run); best of ``repeat`` runs, the nominal and the robust runs alternating.  ``nature``
    "min" solves ``Pminmin`` instead; with ``toggle="_OPTIMISTIC_LOWER"`` it compares the
    exact lower iterate (off) with the stale-step upper iterate and a verified lower bound
    (on, the default).
    """
    import mcadas.engine.robust as er

    n = imdp.n_states
    rng = np.random.default_rng(2)
    u = rng.random(n)
    target, phi = u < 0.01, u < 0.98          # 2% of the states fail
    nominal = Bellman(make_system(imdp.nominal(), np.ones(n, bool), np.zeros(n)), "min")
    x0 = target.astype(float)
    t_nom = float("inf")
    best = {}
    res = {}
    it_phase = {}
    solve = er._solve
    spent = []

    def timed(*a, **kw):          # the iteration phase alone (after the precomputations)
        t0 = time.process_time()
        out = solve(*a, **kw)
        spent.append(time.process_time() - t0)
        return out

    er._solve = timed
    try:
        for _ in range(repeat):
            for amort in variants:
                t_nom = min(t_nom, _iterate(nominal, x0.copy(), target, 100))
                setattr(er, toggle, amort)
                spent.clear()
                t0 = time.process_time()
                r = er.robust_until_probabilities(imdp, phi, target, nature=nature, ctrl="min")
                t = time.process_time() - t0
                if t < best.get(amort, float("inf")):
                    best[amort], res[amort], it_phase[amort] = t, r, sum(spent)
    finally:
        er._solve = solve
        setattr(er, toggle, True)
    if res[True].iterations == 0 or "acyclic" in res[True].method:
        print(f"  solve: {res[True].method} (no iteration)")
        return
    print(f"  solve Pmin{nature} [phi U target] (target 1%, not phi 2% of the states): "
          f"nominal iteration {t_nom * 1e3:.2f} ms")
    if toggle == "_OPTIMISTIC_LOWER":
        names = ("exact lower iterate", "upper iterate, lower bound verified")
    else:
        names = ("exact steps, both sides",
                 "amortised lower side" if nature == "max" else "certified upper side")
    for amort, name in zip((False, True), names):
        if amort not in res:
            continue
        r = res[amort]
        ti = it_phase[amort]
        print(f"    {name:24s} {best[amort]:6.2f} s (iteration phase {ti:6.2f} s, the rest "
              f"graph precomputations), {r.iterations:4d} iterations, "
              f"{ti / r.iterations * 1e3:7.2f} ms/it "
              f"({ti / r.iterations / t_nom:.2f}x a nominal iteration; target <= 3x), "
              f"{r.method}, max gap {float(np.max(r.upper - r.lower)):.1e}")
    if len(res) < 2:
        return it_phase[True] / res[True].iterations / t_nom
    d = float(np.max(np.abs(res[True].values - res[False].values)))
    print(f"    values differ by at most {d:.1e}; bounds overlap: "
          f"{bool((res[True].lower <= res[False].upper + 1e-12).all() and (res[False].lower <= res[True].upper + 1e-12).all())}")
    return it_phase[True] / res[True].iterations / t_nom


def synthetic(n=200_000, seed=1):
    rng = np.random.default_rng(seed)
    R = n
    d = 3
    rows = np.repeat(np.arange(R), d)
    # three distinct successors per row at random places
    cols = ((rng.integers(0, n, size=R)[:, None] + np.array([0, 1, 2])[None, :]
             * rng.integers(1, n // 3, size=R)[:, None]) % n).ravel()
    p = rng.dirichlet(np.ones(d), size=R).ravel()
    lo = p * 0.8
    up = np.minimum(1.0, p * 1.2)
    return IntervalMdp.from_arrays(n, np.arange(R), rows, cols, lo, up, initial_states=[0])


_COLD = """
import sys, time
sys.path.insert(0, {bench!r})
from _common import DEFAULT_TABLES
from mcadas.adas import Scenario, load_tables
from mcadas.adas.robust import robust_synthesize
from mcadas.adas.synthesis import synthesize
tables = load_tables(DEFAULT_TABLES / "adas_v5")
t0, c0 = time.perf_counter(), time.process_time()
{call}(Scenario("average", 25, 15, 50), tables)
print(time.perf_counter() - t0, time.process_time() - c0)
"""


def synthesis_ratio(sc, tables, repeat=5):
    import os
    import subprocess
    from pathlib import Path

    from mcadas.adas.robust import robust_synthesize
    from mcadas.adas.synthesis import synthesize

    bench = str(Path(__file__).resolve().parent)
    cold = {}
    for call in ("synthesize", "robust_synthesize"):
        out = subprocess.run([sys.executable, "-c", _COLD.format(bench=bench, call=call)],
                             capture_output=True, text=True, check=True, env=os.environ)
        cold[call] = [float(v) for v in out.stdout.split()[-2:]]
    t_nom, _ = _cpu_best_of(lambda: synthesize(sc, tables), repeat)
    t_rob, _ = _cpu_best_of(lambda: robust_synthesize(sc, tables), repeat)
    r = robust_synthesize(sc, tables)
    print(f"headline synthesis {sc}: nominal {r.value:.6f}, robust {r.robust_value:.6f}, "
          f"nominal policy's worst case {r.nominal_worst:.6f}, best case {r.best_case:.6f}")
    (nw, nc), (rw, rc) = cold["synthesize"], cold["robust_synthesize"]
    print(f"  cold (first call, fresh process): nominal synthesize {nc:.3f} s CPU "
          f"({nw:.3f} s wall), robust_synthesize {rc:.3f} s CPU ({rw:.3f} s wall; "
          f"{rc / nc:.2f}x CPU)")
    print(f"  warm (best of {repeat}, CPU): nominal synthesize {t_nom:.3f} s, "
          f"robust_synthesize {t_rob:.3f} s ({t_rob / t_nom:.2f}x; target well under 1 s)")


def robust_case(sc, tables, label, synthesis=False):
    """The interval ADAS MDP of ``sc``: build and robust Pminmax check (CPU and wall
    time), the nominal build and check, and with ``synthesis`` the whole
    ``robust_synthesize`` of the scenario (one call, CPU and wall)."""
    from mcadas.adas.robust import robust_synthesize

    c0, t0 = time.process_time(), time.perf_counter()
    m, info = interval_adas_mdp(sc, tables, confidence=0.95)
    c_build, t_build = time.process_time() - c0, time.perf_counter() - t0
    c0 = time.process_time()
    r = mcadas.check(m, "Pminmax=? [F crash]")
    c_check = time.process_time() - c0
    c0, nom_t0 = time.process_time(), time.perf_counter()
    nominal = mcadas.adas.build_adas_mdp(sc, tables)
    nc, nb = time.process_time() - c0, time.perf_counter() - nom_t0
    c0 = time.process_time()
    rn = mcadas.check(nominal, "Pmin=? [F crash]")
    nck = time.process_time() - c0
    print(f"{label} {sc}: interval MDP {m.n_states} states, {m.n_choices} choices, "
          f"{m.n_transitions} transitions, {info.rows_used} table rows")
    print(f"  build {c_build:.2f} s CPU ({t_build:.2f} s wall), robust check Pminmax "
          f"{c_check:.3f} s CPU ({r.time_s:.3f} s wall; {r.method}, {r.accuracy}): "
          f"{r.value:.6f}")
    print(f"  nominal: build {nc:.2f} s CPU ({nb:.2f} s wall), check Pmin {nck:.3f} s CPU "
          f"({rn.time_s:.3f} s wall): {rn.value:.6f}")
    if synthesis:
        del m, nominal
        c0, t0 = time.process_time(), time.perf_counter()
        s = robust_synthesize(sc, tables)
        cs, ts = time.process_time() - c0, time.perf_counter() - t0
        print(f"  robust_synthesize (mcadas adas synthesize --confidence 0.95): {cs:.2f} s CPU "
              f"({ts:.2f} s wall; target a few seconds): nominal {s.value:.6f}, robust "
              f"{s.robust_value:.6f}, nominal policy's worst case {s.nominal_worst:.6f}")
    return r


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps-only", action="store_true", help="only section 1")
    ap.add_argument("--synthesis-only", action="store_true", help="only section 2")
    ap.add_argument("--largest-only", action="store_true", help="only section 3")
    args = ap.parse_args(argv)
    from mcadas.pctl.parser import parse_property
    parse_property("Pmin=? [F crash]")        # build the property parser once, untimed
    tables = load_tables(DEFAULT_TABLES / "adas_v5")
    head = Scenario("average", 25, 15, 50)
    if args.largest_only:
        robust_case(Scenario("cautious", 21, 19, 68), tables, "largest", synthesis=True)
        return 0
    if args.synthesis_only:
        synthesis_ratio(head, tables)
        return 0
    m, _ = interval_adas_mdp(head, tables, confidence=0.95)
    step_ratio(m, "headline ADAS interval MDP")
    solve_ratio(m, "headline ADAS interval MDP")
    syn = synthetic()
    step_ratio(syn, "synthetic: every row an interval row")
    solve_ratio(syn, "synthetic: every row an interval row")
    solve_ratio(syn, "synthetic: every row an interval row", repeat=2, nature="min",
                toggle="_OPTIMISTIC_LOWER")
    if args.steps_only:
        return 0
    synthesis_ratio(head, tables)
    robust_case(head, tables, "headline")
    if not args.quick:
        robust_case(Scenario("cautious", 21, 19, 68), tables, "largest", synthesis=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

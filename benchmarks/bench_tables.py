"""Benchmark (and optionally validate) mcadas's simulated lane-change tables.

Usage::

    python benchmarks/bench_tables.py                     # time human + 3-gain tables
    python benchmarks/bench_tables.py --runs 100 --only human
    python benchmarks/bench_tables.py --agreement DIR     # + compare with DIR/control_table.csv
                                                          #   (human_final or adas_v5 layout)

Timings never use the cache.  Throughput is reported as simulated run-steps (one 0.5 s step
of one Monte-Carlo run) per second and as rows x runs x steps per second, where "steps" is
the mean number of steps per run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mcadas.adas.lanechange import (control_table_keys, simulate_lane_changes)
from mcadas.adas.tables import ADAS_GAINS, D_LC_MAX, HUMAN_GAINS, N_V, load_control_table


def bench(gains, runs, seed, label):
    """Simulate a full table exactly as simulate_control_table does (stream g for gain set g)."""
    G = len(gains)
    lane, _, d, v1, v2 = control_table_keys(1)
    shape = (2, G, D_LC_MAX, N_V, N_V)
    out = {f: np.zeros(shape) for f in ("crash", "dx", "vf", "dt")}
    steps = 0
    t0 = time.perf_counter()
    for g, gain in enumerate(gains):
        r = simulate_lane_changes(lane, d, v1, v2, gain, runs=runs, seed=seed, stream=g,
                                  progress=None)
        steps += r.steps
        for f in out:
            out[f][:, g] = getattr(r, f).reshape(2, D_LC_MAX, N_V, N_V)
    el = time.perf_counter() - t0
    rows = G * lane.size
    print(f"{label}: {rows} rows x {runs} runs: {el:.2f} s; {steps} run-steps "
          f"(mean {steps / (rows * runs):.2f} steps per run) = "
          f"{steps / el / 1e6:.2f} M run-steps/s (rows*runs*steps per second)")
    return out


def _q(a):
    qs = np.percentile(a, [1, 5, 25, 50, 75, 95, 99])
    return ("mean %+.4f std %.4f q1/5/25/50/75/95/99 = %s"
            % (a.mean(), a.std(), "/".join(f"{q:g}" for q in qs)))


def agreement(sims, pub, runs):
    """Print the distribution of simulated - published crash probability and delta_x1."""
    n_pub = pub.runs
    pp = pub.crash
    for i, s in enumerate(sims):
        print(f"--- seed {i}")
        ps = s["crash"]
        diff = (ps - pp).ravel()
        pool = ((pp * n_pub + ps * runs) / (n_pub + runs)).ravel()
        se = np.sqrt(pool * (1 - pool) * (1 / n_pub + 1 / runs))
        within = np.abs(diff) <= 2 * se + 1e-12
        inf = (pool > 0) & (pool < 1)
        print(f"Acc? sim-pub: {_q(diff)}")
        print(f"  within 2 binomial SE: all rows {within.mean():.4f}; rows with 0<p<1 "
              f"({inf.sum()}): {within[inf].mean():.4f}; mean Acc? sim {ps.mean():.4f} "
              f"pub {pp.mean():.4f}")
        for lane in (1, 2):
            m = ((pp[lane - 1] < 1) & (ps[lane - 1] < 1)).ravel()
            dd = (s["dx"][lane - 1] - pub.dx[lane - 1]).ravel()[m]
            lo = ((pp[lane - 1] <= 0.5) & (ps[lane - 1] <= 0.5)).ravel()
            dl = (s["dx"][lane - 1] - pub.dx[lane - 1]).ravel()[lo]
            print(f"  delta_x1 lane {lane} (both Acc?<1, {m.sum()} rows): {_q(dd)}")
            print(f"  delta_x1 lane {lane} (both Acc?<=0.5, {lo.sum()} rows): {_q(dl)}")
        dv = (s["vf"] - pub.vf).ravel()
        print(f"  vf1 sim-pub: {_q(dv)}; delta_t equal: {(s['dt'] == pub.dt).mean():.4f}")
    if len(sims) > 1:
        a, b = sims[0], sims[1]
        diff = (a["crash"] - b["crash"]).ravel()
        print(f"--- reference spread, seed 0 - seed 1 (same simulator): Acc? {_q(diff)}")
        for lane in (1, 2):
            m = ((a["crash"][lane - 1] < 1) & (b["crash"][lane - 1] < 1)).ravel()
            dd = (a["dx"][lane - 1] - b["dx"][lane - 1]).ravel()
            lo = ((a["crash"][lane - 1] <= 0.5) & (b["crash"][lane - 1] <= 0.5)).ravel()
            print(f"  delta_x1 lane {lane} (both Acc?<1): {_q(dd[m])}")
            print(f"  delta_x1 lane {lane} (both Acc?<=0.5): {_q(dd[lo])}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--only", choices=["human", "adas"], default=None)
    ap.add_argument("--agreement", metavar="DIR", default=None,
                    help="directory with a published control_table.csv to compare with")
    ap.add_argument("--seeds", type=int, default=3, help="seeds for --agreement")
    args = ap.parse_args(argv)
    res = {}
    if args.only in (None, "human"):
        res["human"] = [bench(HUMAN_GAINS, args.runs, 0, "human table (1 gain set)")]
    if args.only in (None, "adas"):
        res["adas"] = [bench(ADAS_GAINS, args.runs, 0, "ADAS table (3 gain sets)")]
    if args.agreement:
        pub = load_control_table(f"{args.agreement}/control_table.csv")
        which = "human" if pub.n_gains == 1 else "adas"
        gains = HUMAN_GAINS if which == "human" else ADAS_GAINS
        sims = res.get(which, [])
        for seed in range(len(sims), args.seeds):
            sims.append(bench(gains, args.runs, seed, f"{which} table, seed {seed}"))
        if which == "adas":
            for g in range(3):
                print(f"=== gain set C{g + 1}")
                sub = [{f: s[f][:, g:g + 1] for f in s} for s in sims]
                pg = type(pub)(pub.crash[:, g:g + 1], pub.dx[:, g:g + 1], pub.vf[:, g:g + 1],
                               pub.dt[:, g:g + 1], runs=pub.runs)
                agreement(sub, pg, args.runs)
        else:
            agreement(sims, pub, args.runs)


if __name__ == "__main__":
    main()

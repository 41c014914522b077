"""Build, solve and policy times of ADAS synthesis at the headline and the largest case.

Cases (published tables): the headline ADAS MDP (2,25,15,50) with 53,868 states and the
largest ADAS case of SPEC.md section 9, (3,21,19,68) with 448,145 states.  For each it times
(best of ``--repeat``) the MDP build, ``Pmin=? [F crash]`` with the scheduler, the policy's
expected-visit solve and usage summary, and sampling 10,000 runs.  The baseline, measured in the
same run on the same matrix, is one bare ``scipy.sparse`` SpMV ``P @ x`` on the MDP's choice
matrix; the ratios say how many SpMVs each phase costs (value iteration needs hundreds).

Usage::

    python benchmarks/bench_adas.py [--tables DIR] [--repeat 3]

``DIR`` holds ``adas_v5/`` (default: the shared reference tables).  Without them the benchmark
prints a message and exits with status 0 (nothing to measure).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import mcadas
from mcadas.adas.assist import build_adas_mdp
from mcadas.adas.policy import Policy
from mcadas.adas.scenario import Scenario
from mcadas.adas.simulate import sample_runs
from mcadas.adas.tables import load_tables

from _common import DEFAULT_TABLES, best_of  # noqa: E402


def spmv_baseline(model, repeat):
    P = model.transitions
    x = np.random.default_rng(0).random(P.shape[1])
    reps = 20
    t, _ = best_of(lambda: [P @ x for _ in range(reps)], repeat)
    return t / reps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tables", type=Path, default=DEFAULT_TABLES,
                    help="directory with adas_v5/ (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per phase (best is kept)")
    args = ap.parse_args(argv)
    if not (args.tables / "adas_v5").is_dir():
        print(f"skipped: published tables not found under {args.tables} (need adas_v5/)")
        return 0
    tables = load_tables(args.tables / "adas_v5")
    cases = [Scenario(2, 25, 15, 50), Scenario(3, 21, 19, 68)]
    print(f"best of {args.repeat}; baseline = one scipy.sparse SpMV P @ x on the MDP's choice "
          f"matrix; ratio = phase time / baseline")
    print(f"{'case':14s} {'states':>8s} {'choices':>8s} {'transitions':>11s} "
          f"{'phase':>22s} {'time':>10s} {'ratio':>8s}")
    for sc in cases:
        build_adas_mdp(sc, tables)  # warm-up
        tb, m = best_of(lambda: build_adas_mdp(sc, tables), args.repeat)
        base = spmv_baseline(m, args.repeat)
        ts, r = best_of(lambda: mcadas.check(m, "Pmin=? [F crash]", scheduler=True),
                        args.repeat)

        def policy_usage():
            p = Policy.from_result(m, r)
            p.usage()
            return p

        tp, pol = best_of(policy_usage, args.repeat)
        induced = m.induced_dtmc(pol.scheduler)
        tr, rc = best_of(lambda: mcadas.check(induced, "P=? [F crash]"), args.repeat)
        tsim, _ = best_of(lambda: sample_runs(m, 10_000, policy=pol, seed=0), args.repeat)
        assert abs(rc.value - r.value) < 1e-9
        head = f"{str(sc):14s} {m.n_states:8d} {m.n_choices:8d} {m.n_transitions:11d}"
        rows = [("build MDP", tb), (f"Pmin crash={r.value:.9f}", ts),
                ("policy + usage", tp), ("re-check induced DTMC", tr),
                ("sample 10k runs", tsim), ("baseline SpMV", base)]
        for i, (name, t) in enumerate(rows):
            lead = head if i == 0 else " " * len(head)
            print(f"{lead} {name:>22s} {t * 1e3:8.2f}ms {t / base:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

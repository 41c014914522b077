"""Build-time benchmark of the native ADAS model builders.

Times (best of ``--repeat`` runs) the headline human DTMC (2,25,15,50), the headline ADAS MDP
and the largest ADAS case of SPEC.md section 9, (3,21,19,68) with 448,145 states.  Each time
is printed with a ratio against a baseline measured in the same run on the same machine: the
construction of a ``scipy.sparse.csr_matrix`` from the model's own COO arrays (the cheapest
thing any builder has to do at the end).

Usage::

    python benchmarks/bench_build.py [--tables DIR] [--repeat 5]

``DIR`` holds ``human_final/`` and ``adas_v5/`` (default: the shared reference tables).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import scipy.sparse as sp

from mcadas.adas.assist import build_adas_mdp
from mcadas.adas.driver import build_human_dtmc
from mcadas.adas.scenario import Scenario
from mcadas.adas.tables import load_tables

from _common import DEFAULT_TABLES, best_of  # noqa: E402


def baseline(model, repeat):
    coo = model.transitions.tocoo()
    row, col, data, shape = coo.row.copy(), coo.col.copy(), coo.data.copy(), coo.shape
    t, _ = best_of(lambda: sp.csr_matrix((data, (row, col)), shape=shape), repeat)
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tables", type=Path, default=DEFAULT_TABLES,
                    help="directory with human_final/ and adas_v5/ (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per case (best is kept)")
    args = ap.parse_args(argv)
    if not (args.tables / "human_final").is_dir() or not (args.tables / "adas_v5").is_dir():
        print(f"tables not found under {args.tables} (need human_final/ and adas_v5/)",
              file=sys.stderr)
        return 2

    human = load_tables(args.tables / "human_final")
    adas = load_tables(args.tables / "adas_v5")
    cases = [
        ("human DTMC (2,25,15,50)", lambda: build_human_dtmc(Scenario(2, 25, 15, 50), human)),
        ("ADAS MDP   (2,25,15,50)", lambda: build_adas_mdp(Scenario(2, 25, 15, 50), adas)),
        ("ADAS MDP   (3,21,19,68)", lambda: build_adas_mdp(Scenario(3, 21, 19, 68), adas)),
    ]
    print(f"best of {args.repeat} runs; baseline = scipy.sparse.csr_matrix from the model's "
          f"COO arrays")
    print(f"{'case':26s} {'states':>9s} {'choices':>9s} {'transitions':>11s} "
          f"{'build':>10s} {'baseline':>10s} {'ratio':>7s}")
    for name, fn in cases:
        fn()   # warm-up
        t, m = best_of(fn, args.repeat)
        b = baseline(m, args.repeat)
        print(f"{name:26s} {m.n_states:9d} {m.n_choices:9d} {m.n_transitions:11d} "
              f"{t * 1e3:8.1f}ms {b * 1e3:8.2f}ms {t / b:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

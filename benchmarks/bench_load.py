"""Loading speed of the model formats on synthetic models (default: 10 million transitions).

Usage::

    python benchmarks/bench_load.py [--transitions 10_000_000] [--dir /tmp/x] [--keep]

For a DTMC and an MDP of the given size it writes ``.tra`` (PRISM explicit), ``.npz`` and
``.drn`` files with mcadas, then times reading each. The baseline, measured in the same run,
is reading the raw bytes of the ``.tra`` file and parsing all its numbers with one
``np.fromstring`` call: "ratio" is time / baseline.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from mcadas import Dtmc, Mdp
from mcadas.models.io import load_model, read_drn, read_npz, read_prism_explicit, save_model


def synthetic(kind: str, m: int, seed: int = 0):
    """A random model with ``m`` transitions: 4 successors per row, probabilities k/16."""
    rng = np.random.default_rng(seed)
    deg = 4
    rows = m // deg
    n = rows if kind == "dtmc" else rows // 2
    dst = rng.integers(0, n, size=(rows, deg))
    dst.sort(axis=1)
    dst[:, 1:] += np.cumsum(np.diff(dst, axis=1) == 0, axis=1)  # make successors distinct
    dst %= n
    prob = np.tile([0.5, 0.25, 0.125, 0.125], rows)
    indptr = np.arange(0, rows * deg + 1, deg)
    P = sp.csr_matrix((prob, dst.ravel(), indptr), shape=(rows, n))
    P.sum_duplicates()
    labels = {"goal": rng.random(n) < 0.01}
    if kind == "dtmc":
        return Dtmc(P, initial_states=[0], labels=labels)
    return Mdp(P, group_starts=np.arange(0, rows + 1, 2), initial_states=[0], labels=labels)


def timed(f, *a, repeat=1):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f(*a)
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--transitions", type=lambda s: int(s.replace("_", "")),
                    default=10_000_000)
    ap.add_argument("--dir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true")
    args = ap.parse_args(argv)
    d = args.dir or Path(tempfile.mkdtemp(prefix="mcadas-bench-"))
    d.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        for kind in ("dtmc", "mdp"):
            t_gen, model = timed(synthetic, kind, args.transitions)
            paths = {ext: d / f"{kind}{ext}" for ext in (".tra", ".npz", ".drn")}
            writes = {ext: timed(save_model, model, p)[0] for ext, p in paths.items()}
            size = {ext: p.stat().st_size for ext, p in paths.items()}

            def baseline(p=paths[".tra"]):
                return np.fromstring(p.read_bytes(), sep=" ")

            t_base, _ = timed(baseline)
            t_raw, _ = timed(lambda p=paths[".tra"]: np.fromfile(p, np.uint8))
            reads = {".tra": timed(read_prism_explicit, paths[".tra"])[0],
                     ".npz": timed(read_npz, paths[".npz"], repeat=2)[0],
                     ".drn": timed(read_drn, paths[".drn"])[0]}
            m2 = load_model(paths[".npz"])
            assert m2.n_transitions == model.n_transitions
            results.append((kind, model, t_gen, t_raw, t_base, reads, writes, size))
    finally:
        if not args.keep and args.dir is None:
            shutil.rmtree(d, ignore_errors=True)

    for kind, model, t_gen, t_raw, t_base, reads, writes, size in results:
        print(f"\n{kind.upper()}: {model.n_states:,} states, {model.n_choices:,} rows, "
              f"{model.n_transitions:,} transitions (generated in {t_gen:.2f} s)")
        print(f"  baseline: np.fromfile bytes of .tra {t_raw:.3f} s; "
              f"np.fromstring of all its numbers {t_base:.2f} s")
        print(f"  {'format':<6} {'size MB':>8} {'write s':>8} {'read s':>8} "
              f"{'read/baseline':>14}")
        for ext in (".tra", ".npz", ".drn"):
            print(f"  {ext:<6} {size[ext] / 1e6:8.1f} {writes[ext]:8.2f} {reads[ext]:8.2f} "
                  f"{reads[ext] / t_base:14.2f}")


if __name__ == "__main__":
    main()

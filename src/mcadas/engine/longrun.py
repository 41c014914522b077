"""Long-run properties on DTMCs: steady-state probabilities (S=? [phi]) and long-run
average rewards (R=? [S]), from the stationary distributions of the bottom SCCs and a
probability solve on the transient part."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..errors import UnsupportedError
from ..models.model import Model
from . import graph
from ._common import assemble, check_mask
from .dispatch import solve_system
from .env import SolverEnv, resolve_env
from .result import NumericResult
from .system import make_system

__all__ = ["steady_state_probabilities", "long_run_rewards"]


def _stationary(model):
    """BSCC labels and the stationary distribution inside each BSCC (DTMC)."""
    lab = graph.bscc_labels(model)
    inb = lab >= 0
    idx = np.flatnonzero(inb)
    k = int(lab.max()) + 1 if idx.size else 0
    pi = np.zeros(model.n_states)
    if not idx.size:
        return lab, pi, k
    P = model.transitions[idx][:, idx]
    M = (sp.identity(idx.size, format="csr") - P).T.tolil()
    labs = lab[idx]
    first = np.unique(labs, return_index=True)[1]
    rhs = np.zeros(idx.size)
    M = M.tocsr()
    # replace the first equation of each BSCC by its normalisation sum(pi) = 1
    keep = np.ones(idx.size, bool)
    keep[first] = False
    rows_keep = M[np.flatnonzero(keep)].tocoo()
    norm_rows = first[labs]
    rr = np.concatenate([np.flatnonzero(keep)[rows_keep.row], norm_rows])
    cc = np.concatenate([rows_keep.col, np.arange(idx.size)])
    vv = np.concatenate([rows_keep.data, np.ones(idx.size)])
    A = sp.csc_matrix((vv, (rr, cc)), shape=(idx.size, idx.size))
    rhs[first] = 1.0
    import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up
    x = spla.splu(A).solve(rhs)
    pi[idx] = np.clip(x, 0, None)
    return lab, pi, k


def _long_run(model, state_values, env):
    if model.is_mdp:
        raise UnsupportedError("long-run (S) properties are supported on DTMCs only")
    lab, pi, k = _stationary(model)
    inb = lab >= 0
    per_bscc = np.bincount(lab[inb], weights=(pi * state_values)[inb], minlength=k)
    known = np.zeros(model.n_states)
    known[inb] = per_bscc[lab[inb]]
    maybe = ~inb
    # the transient part averages the BSCC values, so it lies in [0, max]: scale by a power
    # of two (exact) so that the probability solvers' a-priori bounds [0, 1] hold
    top = float(known.max(initial=0.0))
    scale = 2.0 ** np.ceil(np.log2(top)) if top > 1.0 else 1.0
    env = resolve_env(env)
    if scale > 1.0 and not env.relative:
        env = env.with_(precision=max(env.precision / scale, 1e-14))
    system = make_system(model, maybe, known / scale)
    out = solve_system(system, None, env, kind="prob")
    v, l, u = assemble(model, maybe, known / scale, out)
    return (v * scale, l * scale, u * scale), out


def steady_state_probabilities(model: Model, phi: np.ndarray, *,
                               env: SolverEnv | None = None) -> NumericResult:
    """Long-run probability of being in ``phi`` (S=? [phi]) on a DTMC."""
    phi = check_mask(model, phi, "phi")
    (v, l, u), out = _long_run(model, phi.astype(float), env)
    # the stationary distributions come from a direct solve; the transient part carries
    # the accuracy of its method
    return NumericResult(np.clip(v, 0, 1), np.clip(l, 0, 1), np.clip(u, 0, 1), out.accuracy,
                         f"bscc + {out.method}", out.iterations)


def long_run_rewards(model: Model, rewards: ArrayLike, *,
                     env: SolverEnv | None = None) -> NumericResult:
    """Long-run average reward (R=? [S]) on a DTMC, per-row (= per-state) rewards."""
    (v, l, u), out = _long_run(model, np.asarray(rewards, float), env)
    return NumericResult(v, l, u, out.accuracy, f"bscc + {out.method}", out.iterations)

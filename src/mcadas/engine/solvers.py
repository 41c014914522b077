"""Numeric methods on a :class:`~mcadas.engine.system.System`.

Preconditions (declared in :data:`mcadas.engine.dispatch.METHOD_TABLE` and ensured by the
entry points): the fixpoint of the
Bellman operator on the system is unique, i.e. the undecided part holds no end component
that could trap a scheduler (collapsed for Pmax and zero-reward Rmin, impossible after
Prob0E for Pmin, Prob0 for DTMCs and the infinity sets for rewards).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError, NotConvergedError, NumericalError
from .acyclic import acyclic_layers, acyclic_solve
from .graph import (
    back_reach,
    condensation_layers,
    edge_sccs,
    group_first,
    index_dtype,
    maximal_end_components,
    nnz_rows,
)
from .system import Bellman, System, sub_system, system_edges

__all__ = [
    "UNIT_ROUNDOFF",
    "acyclic_layers",
    "acyclic_solve",
    "baier_upper_bound",
    "blockwise",
    "bounded_iterate",
    "certify",
    "collapse_end_components",
    "elimination_solve",
    "evaluate_policy",
    "gauss_seidel",
    "greedy_policy",
    "interval_iteration",
    "linear_solve",
    "optimistic_value_iteration",
    "policy_iteration",
    "proper_policy",
    "value_iteration",
]

UNIT_ROUNDOFF = np.finfo(float).eps / 2


def _converged(l, u, eps, relative):
    g = u - l
    if relative:
        return bool(((g <= eps * np.abs(l)) | (g <= 0) | ((l == 0) & (g <= eps))).all())
    return bool((g <= eps).all())


def _diff_small(x_new, x_old, eps, relative):
    d = np.abs(x_new - x_old)
    if relative:
        return bool(((d <= eps * np.abs(x_new)) | (d == 0)).all())
    return bool((d <= eps).all())


# ----------------------------------------------------------------------------- plain VI
#: iterations between two convergence checks of the iterative methods (after the first
#: ``_CHECK_EARLY``, which are all checked): a check costs several full-vector passes, a
#: large share of a step on sparse systems; checking less often only delays the stop
_CHECK_EVERY = 4
_CHECK_EARLY = 16


def value_iteration(system: System, opt, x0: np.ndarray, env):
    """Plain (Jacobi) value iteration from ``x0``.  Its stopping rule is *not* sound:
    callers tag the result as estimated (or certify it)."""
    bell = Bellman(system, opt)
    x = x0.astype(float, copy=True)
    for k in range(1, env.max_iterations + 1):
        y = bell(x)
        if (k <= _CHECK_EARLY or not k % _CHECK_EVERY) and \
                _diff_small(y, x, env.precision, env.relative):
            return y, k
        x = y
    raise NotConvergedError(
        f"value iteration did not converge in {env.max_iterations} iterations "
        f"(last difference {np.max(np.abs(y - x)):.3g})", iterations=env.max_iterations,
        residual=float(np.max(np.abs(y - x))))


# ----------------------------------------------------------------------------- bounded
def bounded_iterate(system: System, opt, k: int, x0: np.ndarray, record: bool):
    """``k`` applications of the Bellman operator on ``system`` from ``x0`` (exact k-step
    values).  With ``record``, also the step-dependent optimal choices (ties broken towards
    the previous choice): ``decisions[j]`` is the choice with ``j + 1`` steps left."""
    bell = Bellman(system, opt)
    x = x0.astype(float, copy=True)
    decisions: list[np.ndarray] = []
    if system.m == 0 and not record:
        return x, decisions         # nothing to step (F<=10^6 with every state decided)
    prev = None
    for _ in range(k):
        q = bell.q(x)
        v = bell.reduce(q)
        if record and bell.opt is not None:
            ch = bell.argopt(q, v, prefer=prev)
            decisions.append(ch)
            prev = ch
        x = v
    return x, decisions


# ----------------------------------------------------------------------------- II
def interval_iteration(system: System, opt, lower: np.ndarray, upper: np.ndarray, env):
    """Iterate a lower and an upper sequence with the same operator until their gap meets
    the precision.  Returns ``(lower, upper, iterations)``.

    The convergence (and crossing) check runs after each of the first ``_CHECK_EARLY``
    steps, then every ``_CHECK_EVERY`` steps.  (The two sequences are two separate
    products: scipy's multi-vector product is slower than two single ones.)"""
    bell = Bellman(system, opt)
    l = lower.astype(float, copy=True)
    u = upper.astype(float, copy=True)
    eps, rel = env.precision, env.relative
    if system.m == 0:
        return l, u, 0
    for k in range(1, env.max_iterations + 1):
        np.maximum(l, bell(l), out=l)
        np.minimum(u, bell(u), out=u)
        if k > _CHECK_EARLY and k % _CHECK_EVERY and k != env.max_iterations:
            continue
        if (l > u + 4 * np.spacing(np.abs(u)) + 1e-15).any():
            s = int(np.flatnonzero(l > u + 4 * np.spacing(np.abs(u)) + 1e-15)[0])
            raise NumericalError(f"interval iteration: lower bound {l[s]!r} crossed upper "
                                 f"bound {u[s]!r} at state {int(system.states[s])}")
        if _converged(l, u, eps, rel):
            return l, np.maximum(u, l), k
    gap = float(np.max(u - l))
    raise NotConvergedError(
        f"interval iteration did not reach precision {eps:g} in {env.max_iterations} "
        f"iterations (largest gap {gap:.3g}); raise max_iterations or try another method",
        iterations=env.max_iterations, residual=gap)


def certify(system: System, opt, x: np.ndarray, env, *, sound_lower: bool = False,
            sound_upper: bool = False, verify_iterations: int = 200):
    """Try to turn an approximate fixpoint into sound bounds (the verification step of
    optimistic value iteration): find ``l <= x <= u`` with ``Phi(l) >= l`` and
    ``Phi(u) <= u``.  By Park induction (unique fixpoint) the true value lies in
    ``[l, u]``.  Returns ``(l, u)`` or ``None``.  ``sound_lower`` / ``sound_upper`` say
    that ``x`` is already known to be a sound bound on that side.

    A guess ``x + delta`` with ``delta`` proportional to ``x`` (or constant) has no slack at
    states without reward: there ``Phi(u) - u`` is the residual of ``x`` (or a rounding
    error), so the check fails although the guess is good.  Like the verification phase of
    Hartmanns & Kaminski (CAV 2020), the guesses are therefore iterated with ``Phi`` (up to
    ``verify_iterations`` times): the slack of the rewarded states spreads to the others.
    Any iterate that passes the check is a sound bound (up to the rounding error of the
    check, which is allowed for); one that crosses ``x`` fails, and so do bounds further
    apart than the precision."""
    bell = Bellman(system, opt)
    # the operator as reduce(q(v)) (bit-identical to bell(v)) for the first applications:
    # after policy iteration one or two usually certify, and the choice-major kernel of
    # bell(v) is a copy of the matrix (wlan-6: ~0.4 GB with its construction) that only
    # pays for itself over many steps
    applied = [0]

    def phi(v: np.ndarray) -> np.ndarray:
        applied[0] += 1
        if applied[0] > 8 or bell.has_kernel():
            return bell(v)
        return bell.reduce(bell.q(v))

    eps = env.precision
    scale = np.maximum(np.abs(x), 0.0)
    floor = 64 * np.spacing(np.maximum(np.abs(x), 1e-300))
    # the checks Phi(u) <= u are decided up to the rounding error of computing Phi itself
    # (the standard bound of a floating-point dot product), nothing more
    k = int(np.diff(system.A.indptr).max(initial=1)) + 2
    gamma = (k + 1) * UNIT_ROUNDOFF
    tiny = (k + 1) * np.finfo(float).smallest_subnormal
    nonneg = bool((system.A.data >= 0).all() and (system.b >= 0).all())
    absA = None

    def slack(v, bv):
        nonlocal absA
        if nonneg and not (v < 0).any():
            # A, b, v >= 0: |A||v| + |b| is the exact row value q, so every row's rounding
            # error is at most gamma q; the computed min/max ``bv`` is then within
            # gamma / (1 - gamma) of the exact optimum's value (for min: the computed and
            # the exact minimising rows both bound it), so 2 gamma bv + underflow suffices,
            # without a second product and a reduceat
            return 2 * gamma * bv + tiny
        if absA is None:
            absA = abs(system.A)
        row = gamma * (absA @ np.abs(v) + np.abs(system.b))
        return np.maximum.reduceat(row, system.gs[:-1]) if row.size else row

    guesses = []
    # A constant shift keeps Phi(x + c) <= Phi(x) + c exactly (rows are substochastic), so
    # it certifies an exact fixpoint (policy iteration) at once, if c beats the rounding.
    pos = scale[scale > 0]
    c = eps * (float(pos.min()) if env.relative and pos.size else 1.0) * 0.25
    if c > 0 and (c >= floor).all():
        guesses.append(np.full_like(x, c))
    for frac in (0.25, 0.05, 0.01):
        delta = (eps * scale if env.relative else np.full_like(x, eps)) * frac
        guesses.append(np.maximum(delta, floor))
    for delta in guesses:
        u = x if sound_upper else x + delta
        l = x if sound_lower else np.maximum(x - delta, 0.0)
        ok_u, ok_l = sound_upper, sound_lower
        for _ in range(verify_iterations + 1):
            if not ok_u:
                bu = phi(u)
                ok_u = bool((bu <= u + slack(u, bu)).all())
                if not ok_u:
                    u = bu
                    if (u < x).any():
                        break
            if not ok_l:
                bl = phi(l)
                ok_l = bool((bl >= l - slack(l, bl)).all())
                if not ok_l:
                    l = bl
                    if (l > x).any():
                        break
            if ok_u and ok_l:
                if _converged(l, u, eps, env.relative):
                    return l, u
                break
    return None


def optimistic_value_iteration(system: System, opt, env, x0=None):
    """Value iteration from a lower bound, with inductive upper-bound guesses verified by
    :func:`certify` (Hartmanns & Kaminski, CAV 2020).  Needs no a-priori upper bound, so it
    is the default for expected rewards.  Returns ``(lower, upper, iterations)``."""
    bell = Bellman(system, opt)
    x = np.zeros(system.m) if x0 is None else x0.astype(float, copy=True)
    inner_eps = env.precision
    total = 0
    while True:
        for k in range(1, env.max_iterations + 1):
            y = np.maximum(x, bell(x))
            total += 1
            small = (k <= _CHECK_EARLY or not k % _CHECK_EVERY) and \
                _diff_small(y, x, inner_eps, env.relative)
            x = y
            if small:
                break
            if total >= env.max_iterations:
                raise NotConvergedError(
                    f"optimistic value iteration: no certified bound within "
                    f"{env.max_iterations} iterations", iterations=total,
                    residual=float(np.max(np.abs(bell(x) - x))))
        if np.isinf(x).any() or (x > 1e300).any():
            raise NumericalError("values overflow: expected rewards are not finite")
        bounds = certify(system, opt, x, env, sound_lower=True)
        if bounds is not None:
            return bounds[0], bounds[1], total
        inner_eps /= 10
        if inner_eps < 1e-16:
            raise NotConvergedError("optimistic value iteration could not verify an upper "
                                    "bound", iterations=total,
                                    residual=float(np.max(np.abs(bell(x) - x))))


# ----------------------------------------------------------------------------- linear
#: systems up to this many states are solved densely (LAPACK) instead of with SuperLU
DENSE_LINEAR_MAX = 200


def linear_solve(system: System, env):
    """Solve ``(I - A) x = b`` with SuperLU and an a-posteriori error certificate.

    Returns ``(x, err)`` where ``|x* - x| <= err`` componentwise, or ``(x, None)`` when the
    certificate is not trustworthy (ill-conditioning).  The certificate: with the residual
    ``r = b - (I - A) x`` (computed with a rounding bound ``pad``) and ``w = (I - A)^-1 1``
    (nonnegative for a substochastic ``A``), ``|x* - x| <= max(|r| + pad) w``."""
    if not system.deterministic:
        raise InvalidArgumentError("linear solve needs one row per state", parameter="system")
    m = system.m
    if m == 0:
        return np.zeros(0), np.zeros(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if m <= DENSE_LINEAR_MAX:
                # LAPACK's LU (numpy.linalg, loaded with numpy): faster than SuperLU on small
                # systems and no scipy.sparse.linalg import (~60 ms of a small check)
                M = (sp.identity(m, format="csr") - system.A).tocsr()
                xw = np.linalg.solve(M.toarray(), np.column_stack([system.b, np.ones(m)]))
                x, w = xw[:, 0].copy(), xw[:, 1].copy()
                rmax = _residual_bound(M, x, system.b)
            else:
                x, w, rmax = _sparse_lu_solve(system.A, system.b)
    except (RuntimeError, Warning, MemoryError, np.linalg.LinAlgError) as e:
        raise NumericalError(f"linear solve failed: {e}") from None
    if not (np.isfinite(x).all() and np.isfinite(w).all()) or (w < 0).any():
        return x, None
    if UNIT_ROUNDOFF * float(w.max()) >= 0.01:
        return x, None
    err = rmax * w
    err *= 1.02
    err += 2 * UNIT_ROUNDOFF * np.abs(x)
    return x, err


def _residual_bound(M: sp.csr_matrix, x: np.ndarray, b: np.ndarray) -> float:
    """``max |b - M x|`` plus the rounding bound of computing it: each row is a dot
    product of at most ``k`` terms and ``b``, whose error is within ``(k + 2) u`` times
    ``|M| |x| + |b|`` (the standard bound).  ``|M|`` shares ``M``'s index arrays."""
    r = M @ x
    np.subtract(b, r, out=r)
    np.abs(r, out=r)
    k = int(np.diff(M.indptr).max(initial=1))
    absM = sp.csr_matrix((np.abs(M.data), M.indices, M.indptr), shape=M.shape)
    pad = absM @ np.abs(x)
    del absM
    pad += np.abs(b)
    pad *= (k + 2) * UNIT_ROUNDOFF
    r += pad
    return float(r.max(initial=0.0))


#: strongly connected components of at least this many states are ordered inside by
#: reverse Cuthill-McKee in :func:`_sparse_lu_solve` (smaller ones keep the state order)
RCM_SCC_MIN = 256

#: SuperLU's panel size and supernode relaxation.  Its defaults (10 and 5 here) size dense
#: work arrays of ``m`` x panel for the supernodes of dense problems; on the chains of
#: checked models (a few entries per row, almost no fill) they only cost memory and time:
#: csma-3-4's 1.46M-state policy chain factorises in 0.3 s and +110 MiB with 1 and 1,
#: 0.7 s and +560 MiB with the defaults (the same factors)
_SUPERLU_OPTIONS = {"panel_size": 1, "relax": 1}


def _scc_order(C: sp.csr_matrix, ncomp: int, lab: np.ndarray) -> np.ndarray:
    """The states of the chain ``C`` with its strongly connected components ``lab``
    (scipy's numbering: successors first) in a topological order of the components,
    sources first, and inside each component of ``RCM_SCC_MIN`` states or more in reverse
    Cuthill-McKee order (one pass over all of them: the union of their symmetrised
    intra-component graphs)."""
    m = C.shape[0]
    size = np.bincount(lab, minlength=ncomp)
    inner = np.arange(m, dtype=np.int64)       # the order inside a component
    big = size[lab] >= RCM_SCC_MIN
    if big.any():
        from scipy.sparse.csgraph import reverse_cuthill_mckee
        nodes = np.flatnonzero(big)
        loc = np.full(m, -1, np.int64)
        loc[nodes] = np.arange(nodes.size)
        src = nnz_rows(C)
        keep = big[src]
        keep &= lab[src] == lab[C.indices]
        u, v = loc[src[keep]], loc[C.indices[keep]]
        del src, keep
        G = sp.csr_matrix((np.ones(u.size, np.int8), (u, v)), shape=(nodes.size,) * 2)
        del u, v
        G = (G + G.T).tocsr()
        order = reverse_cuthill_mckee(G, symmetric_mode=True)
        del G
        inner[nodes[order]] = np.arange(nodes.size)
    # scipy numbers the components in reverse topological order (successors first); were
    # it otherwise, only the fill would suffer, not the solution
    key = (ncomp - 1 - lab).astype(np.int64)
    key *= m
    key += inner
    return np.argsort(key)


def _sparse_lu_solve(A: sp.csr_matrix, b: np.ndarray, rows: np.ndarray | None = None,
                     certificate: bool = True):
    """``x = (I - C)^-1 c`` for the chain ``C = A[rows]``, ``c = b[rows]`` (``A`` and ``b``
    themselves without ``rows``) by SuperLU, one step of iterative refinement included;
    with ``certificate`` also ``w = (I - C)^-1 1`` and the residual bound of ``x``
    (:func:`_residual_bound`), else ``None`` for both.

    ``M = I - C`` of a Markov chain is block triangular in a topological order of its
    strongly connected components, and chains of checked models are mostly acyclic
    (wlan-2 under a policy: every state its own component; zeroconf: 59,604 components of
    60,463 states).  In that order (sources first) an LU without reordering fills only the
    diagonal blocks: 2-3x faster than SuperLU's COLAMD ordering on QVBS models, with as
    little fill or less.  Inside a component of ``RCM_SCC_MIN`` states or more the order
    is reverse Cuthill-McKee's on its symmetrised graph (a small profile, which bounds the
    fill of an LU without pivoting): zeroconf-1000-8's Pmin chain (a component of 85,462
    states) factorises in 0.6 s against COLAMD's 2.4 s, with 10% more fill.  The
    permuted matrix is gathered once from ``A`` (a policy's chain is not kept unpermuted
    beside it), in CSR, and factorised as the CSC matrix of its transpose (the same
    arrays, no conversion), solved with ``trans='T'``: ``M`` has diagonally dominant rows
    (``C`` is substochastic), so its transpose has diagonally dominant columns and partial
    pivoting keeps the diagonal.  The caller's a-posteriori certificate does not depend on
    the ordering."""
    import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up

    C = A if rows is None else A[rows]
    c = b if rows is None else b[rows]
    m = C.shape[0]
    G = C
    if not G.has_canonical_format:
        G = G.copy()
        G.sum_duplicates()
    from scipy.sparse.csgraph import connected_components  # lazy: ~50 ms of start-up
    ncomp, lab = connected_components(G, directed=True, connection="strong")
    del G
    idt = index_dtype(m + 1)
    perm = _scc_order(C, ncomp, lab).astype(idt)
    del lab
    pos = np.empty(m, idt)
    pos[perm] = np.arange(m, dtype=idt)
    if rows is None:
        Ap = C[perm]
    else:
        del C
        Ap = A[rows[perm]]
    Ap.indices = pos[Ap.indices].astype(Ap.indices.dtype, copy=False)
    Ap.has_sorted_indices = False
    Ap.sort_indices()
    Mp = (sp.identity(m, format="csr", dtype=float) - Ap).tocsr()
    del Ap
    Mp.sort_indices()
    if certificate:
        rhs = np.empty((m, 2))
        rhs[:, 0] = c[perm]
        rhs[:, 1] = 1.0
    else:
        rhs = c[perm]
    if ncomp == m and (Mp.indices >= np.repeat(np.arange(m, dtype=idt),
                                               np.diff(Mp.indptr))).all():
        # an acyclic chain (wlan-2 under a policy): upper triangular in that order, one
        # compiled back substitution.  Rows scaled to a unit diagonal once, sharing Mp's
        # index arrays and solved in place: scipy's triangular solve otherwise copies the
        # matrix and scales it by a sparse product on every call (wlan-6, 5.0M states:
        # ~800 MB of temporaries over the two solves of each policy evaluation)
        d = Mp.diagonal()
        if not (d > 0).all():
            raise NumericalError("policy evaluation failed: a state cannot leave its chain")
        inv_d = 1.0 / d
        del d
        S = sp.csr_matrix((Mp.data * np.repeat(inv_d, np.diff(Mp.indptr)), Mp.indices,
                           Mp.indptr), shape=(m, m))
        S.has_sorted_indices = True

        def solve(r: np.ndarray) -> np.ndarray:
            r = r * (inv_d if r.ndim == 1 else inv_d[:, None])
            return spla.spsolve_triangular(S, r, lower=False, overwrite_A=True,
                                           overwrite_b=True, unit_diagonal=True)
    else:
        MT = sp.csc_matrix((Mp.data, Mp.indices, Mp.indptr), shape=(m, m))
        lu = spla.splu(MT, permc_spec="NATURAL", **_SUPERLU_OPTIONS)
        del MT

        def solve(r: np.ndarray) -> np.ndarray:
            return lu.solve(r, trans="T")
    sol = solve(rhs)
    del rhs
    # one step of iterative refinement of the solution (a solve with the factors at hand):
    # policy iteration's certificate starts from this value, and a residual above its
    # rounding slack costs ~100 verification steps (wlan-2 Rmax)
    cp = c[perm]
    xp = sol[:, 0].copy() if certificate else sol
    xp += solve(cp - Mp @ xp)
    rmax = _residual_bound(Mp, xp, cp) if certificate else None
    del Mp, solve
    x = np.empty(m)
    x[perm] = xp
    if not certificate:
        return x, None, None
    w = np.empty(m)
    w[perm] = sol[:, 1]
    return x, w, rmax


def elimination_solve(system: System):
    """Subtraction-free state elimination (the GTH idea) on a small deterministic system.

    Every denominator ``1 - p_kk`` is computed as the sum of the remaining outgoing
    probabilities, so no cancellation occurs; the result has a small *relative* error
    (entrywise perturbation theory, O'Cinneide 1993).  Dense: O(m^3).
    """
    m = system.m
    M = system.A.toarray()
    y = system.b.astype(float).copy()            # value flowing into known states
    out = system.leave.astype(float).copy()      # mass into known states (any value)
    np.fill_diagonal(M, 0.0)
    for k in range(m):
        den = M[k, k + 1:].sum() + out[k]
        if den <= 0:
            raise NumericalError(f"state {int(system.states[k])} cannot leave the undecided "
                                 f"states (elimination)")
        f = M[k + 1:, k] / den
        nz = np.flatnonzero(f)
        if nz.size:
            rows = k + 1 + nz
            M[np.ix_(rows, np.arange(k + 1, m))] += np.outer(f[nz], M[k, k + 1:])
            y[rows] += f[nz] * y[k]
            out[rows] += f[nz] * out[k]
        M[k + 1:, k] = 0.0
        M[k, k] = den  # store the denominator
    x = np.zeros(m)
    for k in range(m - 1, -1, -1):
        x[k] = (M[k, k + 1:] @ x[k + 1:] + y[k]) / M[k, k]
    return x


# ----------------------------------------------------------------------------- policy it.
def evaluate_policy(system: System, choice: np.ndarray):
    rows = system.gs[:-1] + choice
    sub = System(system.A[rows], system.b[rows], np.arange(system.m + 1), system.states,
                 system.rows[rows], system.closed[rows], system.offdiag[rows],
                 system.leave[rows])
    return sub


def _policy_values(system: System, choice: np.ndarray) -> np.ndarray:
    """The values of a policy (local row ``choice`` per state): the solution of its chain,
    without the linear solve's certificate (policy iteration certifies its final values
    with :func:`certify`; an evaluation only has to be accurate enough to improve on)."""
    rows = system.gs[:-1] + choice
    m = system.m
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if m <= DENSE_LINEAR_MAX:
                sub = evaluate_policy(system, choice)
                M = np.eye(m) - sub.A.toarray()
                return np.linalg.solve(M, sub.b)
            return _sparse_lu_solve(system.A, system.b, rows, certificate=False)[0]
    except (RuntimeError, Warning, MemoryError, np.linalg.LinAlgError) as e:
        raise NumericalError(f"policy evaluation failed: {e}") from None


def policy_iteration(system: System, opt, choice: np.ndarray, env):
    """Howard's policy iteration from a proper policy; switches only on strict improvement.
    Returns ``(x, choice, iterations)``; NotConvergedError after ``env.max_iterations``
    policy evaluations without a stable policy."""
    bell = Bellman(system, opt)
    choice = choice.astype(np.int64, copy=True)
    gain = 0.0
    for k in range(1, env.max_iterations + 1):
        x = _policy_values(system, choice)
        if not np.isfinite(x).all():
            raise NumericalError("policy evaluation failed (improper policy?)")
        q = bell.q(x)
        best = bell.reduce(q)
        cur = q[system.gs[:-1] + choice]
        tol = 1e-12 * np.maximum(1.0, np.abs(x))
        better = (best > cur + tol) if opt == "max" else (best < cur - tol)
        if not better.any():
            return x, choice, k
        gain = float(np.max(np.abs(best - cur)[better]))
        new = bell.argopt(q, best)
        choice[better] = new[better]
    raise NotConvergedError(f"policy iteration did not stabilise in {env.max_iterations} "
                            f"iterations (last improvement {gain:.3g}); raise max_iterations "
                            f"or try another method", iterations=env.max_iterations,
                            residual=gain)


def greedy_policy(system: System, opt, *, chunk: int = 16, max_steps: int = 128
                  ) -> np.ndarray:
    """A starting policy for policy iteration from a few value-iteration steps: iterate from
    0 in chunks of ``chunk``, ``2 chunk``, ``4 chunk`` ... steps until the greedy policy no
    longer changes between two chunks (about ``max_steps`` steps at most).  Each step costs one SpMV, each policy
    evaluation a sparse LU, so a good start saves most of the evaluations.

    Only for systems on which *every* policy is proper (probabilities after Prob0E or end
    component collapse; rewards under max after Prob1A): the greedy policy of arbitrary
    values must be a valid start."""
    bell = Bellman(system, opt)
    x = np.zeros(system.m)
    prev = None
    done = 0
    while done < max_steps:
        for _ in range(chunk):
            x = bell(x)
        done += chunk
        q = bell.q(x)
        ch = bell.argopt(q, bell.reduce(q), prefer=prev)
        if prev is not None and np.array_equal(ch, prev):
            break
        prev = ch
        chunk *= 2
    return ch


def proper_policy(system: System) -> np.ndarray:
    """A policy that leaves the system almost surely: at every state a row that moves one
    BFS layer closer to a row with mass leaving the system (the ProbGreater0E/Prob1E
    scheduler of design/algorithms.md section 10).  States that cannot leave get row 0."""
    g = _Graph(system)
    exits = system.leave > 0
    src = np.zeros(system.m, bool)
    src[system.row_state[exits]] = True
    _, dist = back_reach(g, src, distances=True)
    big = np.iinfo(np.int64).max // 2
    d = np.where(dist < 0, big, dist)
    A = system.A
    rowmin = np.full(A.shape[0], big, np.int64)
    nz = np.diff(A.indptr) > 0
    if A.nnz:
        rowmin[nz] = np.minimum.reduceat(d[A.indices], A.indptr[:-1][nz])
    rs = system.row_state
    good = np.where(d[rs] == 0, exits, rowmin == d[rs] - 1)
    first = group_first(g, good)
    return np.where(first >= 0, first - system.gs[:-1], 0)


# ----------------------------------------------------------------------------- EC collapse
class _Graph:
    """Adapter so the graph algorithms run on a System."""

    def __init__(self, system: System):
        self.transitions = system.A
        self.group_starts = system.gs
        self.row_state = system.row_state
        self.n_states = system.m
        self.n_choices = system.n_rows

    @property
    def transposed(self):
        if "_t" not in self.__dict__:
            self._t = self.transitions.T.tocsr()
        return self._t


def collapse_end_components(system: System, rows: np.ndarray | None = None, *,
                            stop_rows: bool = False):
    """Collapse the maximal end components of the system (using only closed rows, further
    restricted to ``rows``).  Returns ``(quotient, new_id, mec_label, internal_rows)`` or
    ``(system, identity, None, None)`` when there is none.  The quotient's ``rows`` index the
    parent's rows (-1 for added rows).  A collapsed state without exit rows gets one empty
    row, which leaves to a value-0 sink; with ``stop_rows`` every collapsed state gets one
    (the option to stay in the end component forever, for total rewards).
    """
    m = system.m
    allowed = system.closed.copy()
    if rows is not None:
        allowed &= rows
    if not allowed.any() or m == 0:
        return system, np.arange(m), None, None
    label, internal = maximal_end_components(_Graph(system), np.ones(m, bool), allowed)
    if (label < 0).all():
        return system, np.arange(m), None, None
    k = int(label.max()) + 1
    non = label < 0
    new_id = np.empty(m, np.int64)
    n_non = int(non.sum())
    new_id[non] = np.arange(n_non)
    new_id[~non] = n_non + label[~non]
    mq = n_non + k
    keep_rows = np.flatnonzero(~internal)
    owner = new_id[system.row_state[keep_rows]]
    order = np.argsort(owner, kind="stable")
    keep_rows = keep_rows[order]
    owner = owner[order]
    counts = np.bincount(owner, minlength=mq)
    empty = np.arange(n_non, mq) if stop_rows else np.flatnonzero(counts == 0)
    sub = system.A[keep_rows].tocoo()
    rows_idx = sub.row
    A_rows = np.concatenate([keep_rows, np.full(empty.size, -1)])
    A_owner = np.concatenate([owner, empty])
    order2 = np.argsort(A_owner, kind="stable")
    inv = np.empty_like(order2)
    inv[order2] = np.arange(order2.size)
    Aq = sp.csr_matrix((sub.data, (inv[rows_idx], new_id[sub.col])),
                       shape=(A_rows.size, mq))
    Aq.sum_duplicates()
    A_rows = A_rows[order2]
    valid = A_rows >= 0
    safe = np.where(valid, A_rows, 0)
    b = np.where(valid, system.b[safe], 0.0)
    closed = np.where(valid, system.closed[safe], False)
    # probability of leaving the quotient state, summed from stored entries (no 1 - p)
    own = A_owner[order2]
    nr = nnz_rows(Aq)
    off = Aq.indices != own[nr]
    leave = np.where(valid, system.leave[safe], 1.0)   # added rows leave to a 0 sink
    offdiag = np.bincount(nr[off], weights=Aq.data[off], minlength=Aq.shape[0]) + leave
    gs = np.concatenate([[0], np.cumsum(np.bincount(own, minlength=mq))])
    states = np.full(mq, -1, np.int64)
    states[new_id[non]] = system.states[non]
    q = System(Aq, b, gs, states, A_rows, closed, offdiag, leave)
    return q, new_id, label, internal



# ----------------------------------------------------------------------------- reward bounds
def baier_upper_bound(system: System) -> float:
    """A sound upper bound on the expected total reward ``b`` collected before leaving the
    system, valid for every scheduler when the system holds no end component (Baier, Klein,
    Leuschner, Parker, Wunderlich, CAV 2017, "variant 2").

    Layer by layer, ``d[s]`` lower-bounds the probability of leaving the SCC of ``s`` (or the
    system) before returning to ``s``; ``1/d[s]`` then bounds the expected visits of ``s``.
    Raises NumericalError when a state can never leave (an end component remains)."""
    m = system.m
    if m == 0:
        return 0.0
    A = system.A
    nr = nnz_rows(A)
    src = system.row_state[nr]
    _, scc = edge_sccs(m, src, A.indices)
    same = scc[A.indices] == scc[src]
    d = np.zeros(m)
    done = np.zeros(m, bool)
    exits = system.leave > 0
    while True:
        in_t = done[A.indices]
        hit = np.bincount(nr[in_t], minlength=A.shape[0]) > 0
        can = exits | hit
        cand = np.logical_and.reduceat(can, system.gs[:-1]) & ~done
        if not cand.any():
            break
        w = np.where(in_t, A.data * np.where(same, d[A.indices], 1.0), 0.0)
        val = system.leave + np.bincount(nr, weights=w, minlength=A.shape[0])
        dm = np.minimum.reduceat(val, system.gs[:-1])
        d[cand] = dm[cand]
        done |= cand
    if not done.all() or (d[done] <= 0).any():
        s = int(np.flatnonzero(~done | (d <= 0))[0])
        raise NumericalError(f"no finite reward bound: state {int(system.states[s])} may "
                             f"stay in the undecided states forever")
    maxrew = np.maximum.reduceat(system.b, system.gs[:-1])
    bound = float(np.sum(maxrew / d))
    if not np.isfinite(bound):
        raise NumericalError("reward upper bound overflows")
    return bound * (1 + 1e-9) + 1e-300


# ----------------------------------------------------------------------------- Gauss-Seidel
def gauss_seidel(system: System, opt, x0: np.ndarray, env):
    """Gauss-Seidel value iteration.  For one row per state each sweep is the triangular solve
    ``(I - L) x' = U x + b`` (in state order); with choices, states are swept in blocks of the
    topological order of their SCCs, Jacobi inside a block.  The stopping rule is not sound:
    results are estimated, like plain value iteration."""
    if system.deterministic:
        A = system.A.tocsr()
        L = sp.tril(A, k=-1, format="csr")
        Upart = (A - L).tocsr()
        M = (sp.identity(system.m, format="csr") - L).tocsr()
        x = x0.astype(float, copy=True)
        for k in range(1, env.max_iterations + 1):
            import scipy.sparse.linalg as spla  # lazy: ~60 ms of start-up
            y = spla.spsolve_triangular(M, Upart @ x + system.b, lower=True)
            if _diff_small(y, x, env.precision, env.relative):
                return y, k
            x = y
        raise NotConvergedError(
            f"Gauss-Seidel did not converge in {env.max_iterations} iterations",
            iterations=env.max_iterations, residual=float(np.max(np.abs(y - x))))
    return blockwise(system, opt, x0, env)


def blockwise(system: System, opt, x0, env):
    """Block Gauss-Seidel for MDPs: plain value iteration inside each topological layer of
    SCCs, bottom-up, so every layer starts from converged downstream values."""
    layer, nl = condensation_layers(system.m, *system_edges(system))
    x = x0.astype(float, copy=True)
    order = np.argsort(layer, kind="stable")
    bounds = np.searchsorted(layer[order], np.arange(nl + 1))
    total = 0
    for L in range(nl):
        idx = order[bounds[L]:bounds[L + 1]]
        sub = sub_system(system, idx, x)
        xs, it = value_iteration(sub, opt, x[idx], env)
        x[idx] = xs
        total += it
    return x, total

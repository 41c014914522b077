"""Step bounds and path objectives shared by the checker and the lexicographic handler:
``F a``, ``a U b`` and their ``<=k`` forms as :class:`mcadas.engine.product.PathObjective`."""

from __future__ import annotations

import numpy as np

from ..errors import PropertyError, UnsupportedError
from . import ast as A

__all__ = ["steps", "step_window", "path_objective"]


def steps(k, what) -> int:
    if isinstance(k, bool) or int(k) != k or k < 0:
        raise PropertyError(f"step bound {what}{k} must be a non-negative integer")
    return int(k)


def step_window(bound: A.StepBound | None, checker):
    """(lower_steps, k) for engine.bounded_until_probabilities, or None if unbounded."""
    if bound is None:
        return None
    lo = None if bound.lower is None else steps(checker.constant(bound.lower), ">=")
    hi = None if bound.upper is None else steps(checker.constant(bound.upper), "<=")
    if lo is not None and bound.lower_strict:
        lo += 1
    if hi is not None and bound.upper_strict:
        if hi == 0:
            raise _empty(bound)
        hi -= 1
    lo = lo or 0
    if hi is None:
        return (lo, None)
    if hi < lo:
        raise _empty(bound)
    return (lo, hi - lo)


def _empty(bound) -> PropertyError:
    # PRISM refuses these too: an empty window is a mistake (F would never hold, G always)
    return PropertyError(f"the step bound {bound} admits no step (an empty window)")


def path_objective(path, checker, what: str):
    """``F a``, ``a U b`` and their ``<=k`` forms as an engine PathObjective."""
    from ..engine.product import PathObjective

    n = checker.model.n_states
    if isinstance(path, A.Eventually):
        left, right = np.ones(n, bool), checker._mask(path.operand)
    elif isinstance(path, A.Until):
        left, right = checker._mask(path.left), checker._mask(path.right)
    else:
        raise UnsupportedError(f"the {what} must be F, U, F<=k or "
                               f"U<=k; got '{path}'")
    window = step_window(path.bound, checker)
    if window is None:
        return PathObjective(left, right)
    lo, k = window
    if lo:
        raise UnsupportedError(f"lower step bounds are not supported in conditional and "
                               f"lexicographic queries "
                               f"('{path}')")
    if k is None:
        return PathObjective(left, right)
    return PathObjective(left, right, k)

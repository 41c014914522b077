"""Argument checks and result assembly shared by the formula-free entry points."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, UnsupportedError
from .result import NumericResult

__all__ = ["check_opt", "check_mask", "assemble", "clip01"]


def check_opt(model, opt: str | None) -> str | None:
    """``opt`` for an MDP (min or max required), ``None`` for a DTMC."""
    if not model.is_mdp:
        return None
    if opt not in ("min", "max"):
        raise UnsupportedError("an MDP query needs min or max (e.g. Pmin=? or Pmax=?): the "
                               "value depends on the scheduler")
    return opt


def check_mask(model, m, what: str) -> np.ndarray:
    """``m`` as a boolean state mask of the model (else a ModelError naming ``what``)."""
    m = np.asarray(m)
    if m.dtype != np.bool_ or m.shape != (model.n_states,):
        raise ModelError(f"{what} must be a boolean mask of length {model.n_states}")
    return m


def assemble(model, maybe, base, out: NumericResult):
    """Per-state (values, lower, upper): ``base`` outside ``maybe``, the solve inside."""
    values = base.astype(float).copy()
    lower = values.copy()
    upper = values.copy()
    values[maybe] = out.values
    lower[maybe] = out.lower
    upper[maybe] = out.upper
    return values, lower, upper


def clip01(v, l, u):
    return np.clip(v, 0, 1), np.clip(l, 0, 1), np.clip(u, 0, 1)

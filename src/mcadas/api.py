"""The facade: ``load_model(path)`` and ``check(model_or_path, "Pmin=? [F crash]")``.

>>> import mcadas
>>> die = mcadas.load_model(mcadas.example_path("die"))
>>> r = mcadas.check(die, 'P=? [F "six"]')
>>> round(r.value, 12), str(r.accuracy)
(0.166666666667, 'bounded')
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from .engine.env import SolverEnv, resolve_env
from .models.io import example_path, load_model
from .pctl import ast as A
from .pctl.checker import Checker
from .pctl.parser import parse_properties, parse_property
from .results import CheckResult

__all__ = ["check", "check_all", "check_many", "load_model", "example_path"]


def _model(model_or_path):
    if isinstance(model_or_path, (str, os.PathLike, Path)):
        return load_model(model_or_path)
    return model_or_path


def _env(env, method, precision, relative):
    env = resolve_env(env)
    changes = {}
    if method is not None:
        changes["method"] = method
    if precision is not None:
        changes["precision"] = precision
    if relative is not None:
        changes["relative"] = relative
    return env.with_(**changes) if changes else env


def check(model_or_path, prop, *, constants: dict | None = None, env: SolverEnv | None = None,
          method: str | None = None, precision: float | None = None,
          relative: bool | None = None, scheduler: bool = False) -> CheckResult:
    """Check one property on a model (or a model file).

    Parameters
    ----------
    model_or_path : Dtmc, Mdp, str or Path
    prop : str or mcadas.pctl.ast.Expr
        PRISM/Storm syntax, e.g. ``'Pmin=? [F crash]'`` or ``'P=? [F x=500 & t<21]'``.
    constants : dict, optional
        Values of constants used in the property (``{"length": 500}``).
    env : SolverEnv, optional
        Solver settings; ``method``/``precision``/``relative`` override single fields.
    scheduler : bool
        Also return an optimal scheduler (MDPs) in ``result.scheduler``.  A DTMC has no
        choices to make: its result keeps ``scheduler=None`` and says so in ``result.notes``.

    Returns
    -------
    CheckResult
    """
    model = _model(model_or_path)
    node = parse_property(prop) if isinstance(prop, str) else prop
    text = str(node)
    if constants:
        node = A.substitute(node, constants)
    r = Checker(model, constants=constants, env=_env(env, method, precision, relative),
                scheduler=scheduler).check(node, text)
    return _dtmc_scheduler_note(model, r) if scheduler else r


#: the note a result gets when a scheduler is asked for on a DTMC
DTMC_SCHEDULER_NOTE = ("scheduler=True on a DTMC: a DTMC makes no choices (its one scheduler "
                       "is trivial), so result.scheduler is None")


def _dtmc_scheduler_note(model, r):
    if model.is_mdp or not isinstance(r, CheckResult):
        return r
    return dataclasses.replace(r, notes=tuple(r.notes) + (DTMC_SCHEDULER_NOTE,))


def check_many(model_or_path, properties, *, constants: dict | None = None,
               env: SolverEnv | None = None, method: str | None = None,
               precision: float | None = None, relative: bool | None = None,
               scheduler: bool = False, errors: str = "raise") -> list:
    """Check a list of properties (strings or parsed nodes) on one model.

    Same results as calling :func:`check` for each, but plain reachability queries with the
    same min/max (``Pmax=? [F x=500 & t<T]`` for many T) are answered in one batched
    backward pass on models whose only cycles are self-loops.  With ``errors="return"`` a
    property that cannot be checked gives its exception in place of a result.
    """
    model = _model(model_or_path)
    nodes = [parse_property(p) if isinstance(p, str) else p for p in properties]
    texts = [str(n) for n in nodes]
    if constants:
        nodes = [A.substitute(n, constants) for n in nodes]
    checker = Checker(model, constants=constants, env=_env(env, method, precision, relative),
                      scheduler=scheduler)
    out = checker.check_many(nodes, texts, errors=errors)
    return [_dtmc_scheduler_note(model, r) for r in out] if scheduler else out


def check_all(model_or_path, properties, *, constants: dict | None = None, **kw
              ) -> list[CheckResult]:
    """Check every property of a property file's text (or a list of property strings)."""
    model = _model(model_or_path)
    if isinstance(properties, str):
        pf = parse_properties(properties, constants=constants)
        props = [p.node for p in pf.properties]
        constants = {**pf.constant_values(constants)}
    else:
        props = list(properties)
    return check_many(model, props, constants=constants, **kw)

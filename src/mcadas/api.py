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
import time
from pathlib import Path
from typing import Any, Iterable, Union, cast

from .engine.env import SolverEnv, resolve_env
from .engine.result import NumericResult
from .models.io import example_path
from .models.io import load_model as _load_explicit
from .models.model import Model
from .pctl import ast as A
from .pctl.checker import Checker
from .pctl.parser import parse_properties, parse_property
from .progress import ProgressCallback
from .results import CheckResult

__all__ = ["check", "check_all", "check_many", "load_model", "example_path", "parse_prism"]


def parse_prism(text: str, *, source: str = "model") -> Any:
    """Parse PRISM-language text into a :class:`mcadas.prism.Program` (see
    :func:`mcadas.prism.parse_prism`)."""
    from .prism import parse_prism as _parse
    return _parse(text, source=source)


def load_model(path: str | os.PathLike[str], *, constants: dict | None = None,
               **kw: Any) -> Any:
    """Load a model file: PRISM language (``.prism``, ``.pm``, ``.nm``, built natively with
    ``constants``), ``.npz``, PRISM explicit ``.tra`` or Storm ``.drn``.

    Keyword arguments go to :func:`mcadas.prism.load_prism` (``fix_deadlocks``,
    ``valuations``, ``progress``) or :func:`mcadas.models.io.load_model`.

    >>> import mcadas
    >>> m = mcadas.load_model(mcadas.example_path("die"))
    >>> m.n_states
    13
    """
    from .prism import is_prism_path, load_prism
    if is_prism_path(path):
        return load_prism(path, constants, **kw)
    if constants:
        from .errors import UserError
        raise UserError(f"{path}: constants can only be given for PRISM-language models "
                        f"(.prism, .pm, .nm)")
    return _load_explicit(path, **kw)


def _first_reward_structure(node):
    import dataclasses

    def go(n):
        if isinstance(n, A.RewardOp) and n.reward is None and not n.steps:
            n = dataclasses.replace(n, reward=1)
        return A._map_children(n, go)
    return go(node)


def _with_model_symbols(model, node, constants):
    """Expand the model's formulas in a property and add the model's constants (PRISM)."""
    if not getattr(model, "__dict__", {}).get("_prism"):
        return node, constants      # not built from PRISM: nothing to expand, no import
    from .prism import model_symbols
    mconsts, formulas = model_symbols(model)
    if getattr(model, "__dict__", {}).get("_prism") and len(model.rewards) > 1:
        # PRISM: R=? without a name means the first reward structure of the file
        node = _first_reward_structure(node)
    if formulas:
        for _ in range(len(formulas) + 1):
            new = A.substitute(node, formulas)
            if new == node:
                break
            node = new
    if mconsts:
        constants = {**mconsts, **(constants or {})}
    return node, constants


ModelLike = Union[Model, str, "os.PathLike[str]"]
PropertyLike = Union[str, A.Expr]


def _model(model_or_path: ModelLike) -> Model:
    if isinstance(model_or_path, (str, os.PathLike, Path)):
        return load_model(model_or_path)
    return model_or_path


def _env(env: SolverEnv | None, method: str | None, precision: float | None,
         relative: bool | None) -> SolverEnv:
    env = resolve_env(env)
    changes: dict[str, Any] = {}
    if method is not None:
        changes["method"] = method
    if precision is not None:
        changes["precision"] = precision
    if relative is not None:
        changes["relative"] = relative
    return env.with_(**changes) if changes else env


def _result(text: str, result: NumericResult, value: object, model: Model,
            seconds: float, value_bounds: tuple | None = None) -> CheckResult:
    """The CheckResult of one property from the checker's numeric result."""
    return CheckResult.from_numeric(text, result, value, states=model.n_states,
                                    initial_states=model.initial_states, time_s=seconds,
                                    value_bounds=value_bounds)


def check(model_or_path: ModelLike, prop: PropertyLike, *, constants: dict | None = None,
          env: SolverEnv | None = None,
          method: str | None = None, precision: float | None = None,
          relative: bool | None = None, scheduler: bool = False,
          lex_tolerance: float = 0.0, progress: bool | str | None = None) -> CheckResult:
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
    lex_tolerance : float
        ``multilex(...)``: accept schedulers within this of the first objective's optimum
        ("within epsilon of the safest"); 0 means exactly optimal.
    progress : {"auto", "bar", "log", "none"}, bool or None
        Progress of long runs on stderr (the epochs of a reward-bounded formula), as
        :mod:`mcadas.progress`: ``None``/``"auto"`` a bar on a terminal, else a log line
        about every 10 s once the work has run that long; ``False``/``"none"`` nothing.

    Returns
    -------
    CheckResult
    """
    model = _model(model_or_path)
    node = parse_property(prop) if isinstance(prop, str) else prop
    text = str(node)
    node, constants = _with_model_symbols(model, node, constants)
    if constants:
        node = cast(A.Expr, A.substitute(node, constants))
    hook = ProgressCallback(progress, "reward-bounded epochs", unit="epochs")
    checker = Checker(model, constants=constants, env=_env(env, method, precision, relative),
                      scheduler=scheduler, lex_tolerance=lex_tolerance,
                      progress=hook if hook.enabled else None)
    if isinstance(node, (A.Multi, A.MultiLex)):   # fronts, vertices: results of their own
        return checker.check(node, text)
    t0 = time.perf_counter()
    try:
        result, value = checker.evaluate(node)
    finally:
        hook.close(failed=True)             # a run cut short by an error; else a no-op
    r = _result(text, result, value, model, time.perf_counter() - t0,
                checker.last_value_bounds)
    return _dtmc_scheduler_note(model, r) if scheduler else r


#: the note a result gets when a scheduler is asked for on a DTMC
DTMC_SCHEDULER_NOTE = ("scheduler=True on a DTMC: a DTMC makes no choices (its one scheduler "
                       "is trivial), so result.scheduler is None")


def _dtmc_scheduler_note(model, r):
    if model.is_mdp or not isinstance(r, CheckResult):
        return r
    return dataclasses.replace(r, notes=tuple(r.notes) + (DTMC_SCHEDULER_NOTE,))


def check_many(model_or_path: ModelLike, properties: Iterable[PropertyLike], *,
               constants: dict | None = None, env: SolverEnv | None = None,
               method: str | None = None, precision: float | None = None,
               relative: bool | None = None, scheduler: bool = False,
               errors: str = "raise") -> list[CheckResult | Exception]:
    """Check a list of properties (strings or parsed nodes) on one model.

    Same results as calling :func:`check` for each, but plain reachability queries with the
    same min/max (``Pmax=? [F x=500 & t<T]`` for many T) are answered in one batched
    backward pass on models whose only cycles are self-loops.  With ``errors="return"`` a
    property that cannot be checked gives its exception in place of a result.
    """
    model = _model(model_or_path)
    nodes = [parse_property(p) if isinstance(p, str) else p for p in properties]
    texts = [str(n) for n in nodes]
    if nodes:
        expanded = [_with_model_symbols(model, n, constants) for n in nodes]
        nodes = [e[0] for e in expanded]
        constants = expanded[0][1]
    if constants:
        nodes = [cast(A.Expr, A.substitute(n, constants)) for n in nodes]
    checker = Checker(model, constants=constants, env=_env(env, method, precision, relative),
                      scheduler=scheduler)
    out = [o if isinstance(o, (Exception, CheckResult))
           else _result(t, o[0], o[1], model, o[2], o[3])
           for t, o in zip(texts, checker.evaluate_many(nodes, errors=errors, texts=texts))]
    return [_dtmc_scheduler_note(model, r) for r in out] if scheduler else out


def check_all(model_or_path: ModelLike, properties: str | Iterable[PropertyLike], *,
              constants: dict | None = None, **kw: Any) -> list[CheckResult | Exception]:
    """Check every property of a property file's text (or a list of property strings)."""
    model = _model(model_or_path)
    props: list[PropertyLike]
    if isinstance(properties, str):
        pf = parse_properties(properties, constants=constants)
        props = [p.node for p in pf.properties]
        constants = {**pf.constant_values(constants)}
    else:
        props = list(properties)
    return check_many(model, props, constants=constants, **kw)

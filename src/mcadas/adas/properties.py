"""Named properties of the driver-assistance case study (SPEC.md section 7.1).

The paper and the code behind it do not compute the same liveness property, so both are
offered under their own names:

============================  ===========================================  ==============================
name                          human DTMC                                   human + ADAS MDP
============================  ===========================================  ==============================
``safety``                    ``P=? [F crash]``                            ``Pmin=? [F crash]``
``liveness:T`` (as coded)     ``P=? [F x=L & t<T]``                        ``Pmax=? [F x=L & t<T]``
``paper-liveness:T``          ``P=? [!crash U (x=L & t<=T)]``              ``Pmax=? [!crash U (x=L & t<=T)]``
``conditional-liveness:T``    ``P=? [F (x=L & t<T) || F x=L]``             ``Pmax=? [F (x=L & t<T) || F x=L]``
``liveness-conditional:T``    (the same as ``conditional-liveness:T``)
``liveness-safest:T``         ``P=? [F x=L & t<T]``                        ``multilex(Pmin=? [F crash], Pmax=? [F x=L & t<T])``
``completeness``              ``P=? [F crash | x=L | t=H]``                ``Pmax=? [F x=L]``
============================  ===========================================  ==============================

``L`` is the road length of the scenario (500 m) and ``H`` its human horizon (30 s).  ``liveness``
without ``:T`` means ``T = 21`` (the paper's Fig. 5(c)).

>>> from mcadas.adas.properties import property_text
>>> property_text("safety", system="adas")
'Pmin=? [F crash]'
>>> property_text("liveness:21", system="adas")
'Pmax=? [F x=500 & t<21]'
>>> property_text("paper-liveness:21", system="human")
'P=? [!crash U (x=500 & t<=21)]'
>>> property_text("P=? [F end]", system="human")   # anything else is PCTL text, unchanged
'P=? [F end]'
>>> str(for_human("Pmin=? [F crash]"))
'P=? [F crash]'
"""

from __future__ import annotations

import dataclasses
import re

from ..errors import InvalidArgumentError, InvalidTypeError, UserError
from ..pctl import ast as A
from ..pctl.parser import parse_property

__all__ = ["NAMED_PROPERTIES", "DEFAULT_LIVENESS_T", "property_text", "resolve",
           "for_human", "is_named"]

#: the names understood by :func:`property_text`
NAMED_PROPERTIES = ("safety", "liveness", "paper-liveness", "conditional-liveness",
                    "liveness-conditional", "liveness-safest", "completeness")
#: deadline used by ``liveness`` without ``:T``
DEFAULT_LIVENESS_T = 21

_NAME_RE = re.compile(r"^\s*([A-Za-z][A-Za-z_-]*)\s*(?::\s*([^\s]*))?\s*$")


def is_named(spec: str) -> bool:
    """Whether ``spec`` looks like a property name (``safety``, ``liveness:21`` ...)."""
    m = _NAME_RE.match(spec)
    return bool(m) and (m.group(1).lower() in NAMED_PROPERTIES or m.group(2) is not None)


def property_text(spec: str, *, system: str = "adas", length: int = 500,
                  horizon: int = 30) -> str:
    """The PCTL text of a named property, or ``spec`` itself if it is not a name.

    Parameters
    ----------
    spec : str
        A name from :data:`NAMED_PROPERTIES`, optionally with ``:T`` (a deadline in s), or
        PCTL text.
    system : {"human", "adas"}
        ``human`` gives ``P=?`` queries, ``adas`` the optimising ``Pmin=?``/``Pmax=?``.
    length, horizon : int
        Road length ``L`` (m) and human horizon ``H`` (s) used in the formulas.

    Raises
    ------
    UserError
        For an unknown name, a bad ``T``, or a property not defined for ``system``.
    """
    if system not in ("human", "adas"):
        raise InvalidArgumentError(f"system must be 'human' or 'adas', got {system!r}")
    if not isinstance(spec, str):
        raise InvalidTypeError(f"a property must be a string, got {type(spec).__name__}")
    m = _NAME_RE.match(spec)
    if not m or not is_named(spec):
        return spec
    name, arg = m.group(1).lower(), m.group(2)
    if name not in NAMED_PROPERTIES:
        raise UserError(f"unknown named property {m.group(1)!r}; use one of "
                        f"{', '.join(NAMED_PROPERTIES)} (liveness names take ':T', e.g. "
                        f"liveness:21) or PCTL text such as 'P=? [F crash]'")
    takes_t = "liveness" in name
    if arg is not None and not takes_t:
        raise UserError(f"property {name!r} takes no ':T' argument")
    T = DEFAULT_LIVENESS_T
    if takes_t and arg is not None:
        if not arg.isdigit() or int(arg) < 1:
            raise UserError(f"{name}:T needs a deadline T in whole seconds >= 1, got {arg!r}")
        T = int(arg)
    human = system == "human"
    L = int(length)
    if name == "safety":
        return "P=? [F crash]" if human else "Pmin=? [F crash]"
    if name == "liveness":
        return f"{'P' if human else 'Pmax'}=? [F x={L} & t<{T}]"
    if name == "paper-liveness":
        return f"{'P' if human else 'Pmax'}=? [!crash U (x={L} & t<={T})]"
    if name in ("conditional-liveness", "liveness-conditional"):
        # on the MDP: the true conditional optimum (docs/conditional-and-lexicographic.md)
        return f"{'P' if human else 'Pmax'}=? [F (x={L} & t<{T}) || F x={L}]"
    if name == "liveness-safest":
        # the safest policies first, then the most often on time among them
        return f"P=? [F x={L} & t<{T}]" if human else \
            f"multilex(Pmin=? [F crash], Pmax=? [F x={L} & t<{T}])"
    # completeness
    return f"P=? [F crash | x={L} | t={int(horizon)}]" if human else f"Pmax=? [F x={L}]"


def resolve(spec, *, system: str = "adas", scenario=None) -> str:
    """:func:`property_text` with ``length``/``horizon`` taken from a scenario (if given)."""
    if not isinstance(spec, str):
        return str(spec)
    kw = {}
    if scenario is not None:
        kw = {"length": scenario.length, "horizon": scenario.horizon_for("human")}
    return property_text(spec, system=system, **kw)


def for_human(prop) -> A.Expr:
    """The same query for the human chain: ``Pmin``/``Pmax`` (and ``Rmin``/``Rmax``) become
    ``P``/``R`` (a DTMC has no choices to optimise over)."""
    node = parse_property(prop) if isinstance(prop, str) else prop
    if isinstance(node, A.MultiLex):   # the human has one policy: the last objective
        node = node.objectives[-1]
    return _strip_opt(node)


def _strip_opt(node):
    if isinstance(node, (A.ProbOp, A.RewardOp, A.SteadyOp)) and node.opt is not None:
        node = dataclasses.replace(node, opt=None)
    if isinstance(node, A.Filter):
        node = dataclasses.replace(node, prop=_strip_opt(node.prop))
    return node

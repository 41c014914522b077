"""The human + ADAS MDP M_ADAS (SPEC.md section 6, the paper's variant 5 ``idm_full_control``).

The ADAS can intervene in three ways, each switchable (:class:`Interventions`):

* **passive suggestions** at the decision-making states of cases D3/D4: ``suggest_change_lane``,
  ``suggest_decelerate``, ``suggest_continue``; the driver complies with probability ``gamma``
  and otherwise decides as usual;
* **active acceleration** in case C1 (following the lead car in the right lane): the human's
  ``a_h`` is replaced by ``a_h + da`` for ``da`` in ``accel_deltas`` (labels ``accel-1``,
  ``accel+0``, ``accel+1``), options outside ``-3..3`` being removed;
* **active steering** in case C4 (lane change): one action per gain set of the 3-gain-set
  control table (``steer_C1``, ``steer_C2``, ``steer_C3``; C1 is the human's own law).

Every other state has one choice, labelled ``drive`` (a human command the ADAS has no say in)
or ``deadlock`` (the self-loop given to a state without a command).  Unlike the human chain
the end of the road is absorbing (the decision-making commands carry the guard
``x < length``) and the horizon is 35 s.

>>> from mcadas.adas.assist import Interventions, build_adas_mdp
>>> from mcadas.adas.scenario import Scenario
>>> from mcadas.adas.tables import Tables
>>> tables = Tables.constant(gain_sets=3, crash=0.1)
>>> m = build_adas_mdp(Scenario("average", 25, 15, 50), tables)
>>> sorted(set(m.action_labels[m.choices_of(0)]))
['accel+0', 'accel+1', 'accel-1']
>>> off = build_adas_mdp(Scenario("average", 25, 15, 50), tables,
...                      interventions=Interventions.none())
>>> off.n_choices == off.n_states
True
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np

from ..errors import InvalidTypeError, UserError
from ..models.model import Mdp
from .driver import (
    _BASE_ACTIONS,
    A_MAX,
    A_MIN,
    ADAS_VARIABLES,
    _check_decimals,
    _check_tables,
    _explore,
    _labels,
    _Rules,
    _transition_matrix,
    _valuations,
    _with_layer_hint,
)
from .scenario import Scenario
from .tables import Tables

__all__ = ["Interventions", "InterventionError", "build_adas_mdp", "accel_label"]


class InterventionError(UserError, ValueError):
    """Bad intervention settings, or settings the given tables cannot support."""


def accel_label(delta: int) -> str:
    """The action label of the active-acceleration option ``delta`` (``accel-1`` ...)."""
    return f"accel{int(delta):+d}"


@dataclass(frozen=True)
class Interventions:
    """Which ADAS interventions the MDP offers (SPEC.md sections 6.1-6.3).

    Parameters
    ----------
    suggest : bool
        Passive suggestions (change lane / decelerate / continue) at D3/D4 states.
    accel : bool
        Active acceleration ``a_h + da`` at the first sub-case of C1.
    steer : bool
        Active steering: a choice of gain set C1/C2/C3 at each lane change (C4).  Needs a
        control table with 3 gain sets.  When off, the C1 rows are used.
    gamma : float
        Responsiveness: probability that the driver follows a suggestion (0..1, default 0.1).
    a_dec : int
        Acceleration stored by ``suggest_decelerate`` (-3..3, default -1).
    accel_deltas : tuple of int
        The offered changes ``da`` in choice order (default ``(-1, 0, 1)``); distinct integers.
    """

    suggest: bool = True
    accel: bool = True
    steer: bool = True
    gamma: float = 0.1
    a_dec: int = -1
    accel_deltas: tuple = (-1, 0, 1)

    def __post_init__(self):
        for name in ("suggest", "accel", "steer"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InterventionError(f"{name} must be True or False, "
                                        f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        g = self.gamma
        if isinstance(g, bool) or not isinstance(g, numbers.Real) or not 0.0 <= float(g) <= 1.0:
            raise InterventionError(f"gamma must be a probability in [0, 1], got {g!r}")
        object.__setattr__(self, "gamma", float(g))
        ad = self.a_dec
        if isinstance(ad, bool) or not isinstance(ad, numbers.Integral) \
                or not A_MIN <= int(ad) <= A_MAX:
            raise InterventionError(f"a_dec must be an integer in {A_MIN}..{A_MAX}, got {ad!r}")
        object.__setattr__(self, "a_dec", int(ad))
        try:
            deltas = tuple(self.accel_deltas)
        except TypeError:
            raise InterventionError(f"accel_deltas must be a sequence of integers, "
                                    f"got {self.accel_deltas!r}") from None
        if any(isinstance(d, bool) or not isinstance(d, numbers.Integral) for d in deltas):
            raise InterventionError(f"accel_deltas must be integers, got {deltas!r}")
        deltas = tuple(int(d) for d in deltas)
        if len(set(deltas)) != len(deltas):
            raise InterventionError(f"accel_deltas must be distinct, got {deltas!r}")
        if self.accel and not deltas:
            raise InterventionError("accel=True needs at least one value in accel_deltas")
        span = A_MAX - A_MIN
        if any(abs(d) > span for d in deltas):
            raise InterventionError(f"accel_deltas must lie in -{span}..{span}, got {deltas!r}")
        object.__setattr__(self, "accel_deltas", deltas)

    @classmethod
    def none(cls) -> "Interventions":
        """All interventions off: one choice per state (the human semantics)."""
        return cls(suggest=False, accel=False, steer=False)

    def without(self, *names: str) -> "Interventions":
        """A copy with the named interventions (``"suggest"``, ``"accel"``, ``"steer"``) off."""
        bad = [n for n in names if n not in ("suggest", "accel", "steer")]
        if bad:
            raise InterventionError(f"unknown intervention {bad[0]!r}; use suggest, accel, steer")
        off: dict[str, Any] = {n: False for n in names}
        return replace(self, **off)

    @property
    def action_names(self) -> tuple[str, ...]:
        """All action labels an MDP built with these settings can carry, by action code."""
        return _BASE_ACTIONS + tuple(accel_label(d) for d in self.accel_deltas)


def build_adas_mdp(scenario: Scenario, tables: Tables, interventions: Interventions | None = None,
                   *, lc_decimals: int | None = 2) -> Mdp:
    """Build the reachable human + ADAS MDP of SPEC.md section 6.

    Parameters
    ----------
    scenario : Scenario
        ``scenario.horizon`` defaults to 35 s here; ``scenario.length`` is the road length.
    tables : Tables
        Lookup tables; with ``interventions.steer`` the control table must have the 3 gain
        sets C1, C2, C3 (``tables/adas_v5``).
    interventions : Interventions, optional
        Which interventions are offered (default: all, as in the paper).
    lc_decimals : int or None, optional
        Rounding of the lane-change branch probabilities (see
        :func:`mcadas.adas.driver.build_human_dtmc`).

    Returns
    -------
    Mdp
        States in BFS order (state 0 initial); valuations
        ``t, crashed, actrState, lC, x, v, a, k_chosen, lane``; labels ``init``, ``crash``,
        ``crashed``, ``end``, ``deadlock``; per-choice ``action_labels``.  The choices of a state
        are in the order cl, dec, con / ``accel_deltas`` / k = 1, 2, 3; identical successors
        within a choice are merged.

    Raises
    ------
    InterventionError
        If ``steer`` is on and the control table has a single gain set.
    """
    R, iv = _adas_rules(scenario, tables, interventions, lc_decimals=lc_decimals)
    E = _explore(R)
    return _mdp(E, R, iv)


def _mdp(E, R, iv, n_init: int = 1) -> Mdp:
    """The MDP of an exploration (states ``0 .. n_init-1`` initial)."""
    names = np.array(iv.action_names, dtype=object)
    counts = np.bincount(E.row_state, minlength=len(E.states))
    return _with_layer_hint(
        Mdp(_transition_matrix(E, chain=False), group_starts=np.concatenate([[0],
            np.cumsum(counts)]), initial_states=np.arange(n_init),
            labels=_labels(E, R.length, n_init),
            valuations=_valuations(E.states, ADAS_VARIABLES),
            action_labels=names[E.row_action]), E.states, R.horizon)


def _adas_rules(scenario, tables, interventions, *, lc_decimals=2, keep_lc_branches=False):
    if not isinstance(scenario, Scenario):
        raise InvalidTypeError(f"scenario must be a mcadas.adas.scenario.Scenario, "
                               f"got {type(scenario).__name__}")
    _check_tables(tables)
    _check_decimals(lc_decimals)
    iv = Interventions() if interventions is None else interventions
    if not isinstance(iv, Interventions):
        raise InvalidTypeError(f"interventions must be an Interventions, got {type(iv).__name__}")
    control = tables.control
    if iv.steer:
        if control.n_gains < 3:
            raise InterventionError(
                f"active steering needs a control table with 3 steering gain sets "
                f"(C1, C2, C3; e.g. tables/adas_v5), but this one has {control.n_gains}; "
                f"use Interventions(steer=False) or load the ADAS table")
        n_steer = 3
    else:
        control = control.human()
        n_steer = 1
    R = _Rules(driver=cast(int, scenario.driver), v0=scenario.v0, v1=scenario.v1,
               x1=scenario.x1,
               length=scenario.length, horizon=scenario.horizon_for("adas"),
               control=control, acc=tables.acc, dm=tables.dm, dm_at_end=False,
               suggest=iv.suggest, gamma=iv.gamma, a_dec=iv.a_dec,
               accel_deltas=iv.accel_deltas if iv.accel else None, n_steer=n_steer,
               lc_decimals=lc_decimals, keep_lc_branches=keep_lc_branches)
    return R, iv

"""One model for several scenarios that differ only in the ego car's initial speed ``v0``.

The successor rules of the human chain and of the human + ADAS MDP depend on the driver type,
the lead car (``v1``, ``x1``), the road length and the horizon, but not on ``v0``: ``v0`` only
sets the initial state.  So the model of a scenario is exactly the part of a bigger model
reachable from its initial state, and scenarios that share everything but ``v0`` (a row of
the Fig. 5(a) grid: v0 = 20..30 at one v1) can share one exploration and one check: their
reachable parts overlap heavily (the 11 models of a grid row have 1.3-3.4 million states in
all, their union 0.4-0.55 million), and every per-state value (reachability, rewards) at a
scenario's initial state is the value of that scenario's own model.

:func:`build_union` builds that model (state ``i`` is the initial state of ``v0s[i]``),
:func:`reachable_sizes` gives each scenario's own model size (states, choices,
transitions), which are those of the model :func:`~mcadas.adas.driver.build_human_dtmc` or
:func:`~mcadas.adas.assist.build_adas_mdp` builds for it.  :func:`per_state` says which
properties have per-state values (and so can be read at each initial state): probability and
reward queries over plain path formulas, not conditional, multi-objective, lexicographic or
filter queries (their values belong to the initial states).

>>> from mcadas.adas.batch import build_union, reachable_sizes
>>> from mcadas.adas.driver import build_human_dtmc
>>> from mcadas.adas.scenario import Scenario
>>> from mcadas.adas.tables import Tables
>>> tables = Tables.constant(crash=0.1)
>>> scen = [Scenario("average", v0, 15, 50) for v0 in (24, 25)]
>>> u = build_union("human", scen, tables)
>>> own = build_human_dtmc(scen[1], tables)
>>> reachable_sizes(u, 2)[1] == (own.n_states, own.n_choices, own.n_transitions)
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidArgumentError
from ..models.model import Dtmc, Model
from .scenario import Scenario

__all__ = ["build_union", "per_state", "reachable_sizes", "union_key"]


def union_key(scenario: Scenario, system: str) -> tuple:
    """What the model of ``scenario`` depends on besides ``v0``: scenarios with equal keys
    can share one :func:`build_union` model."""
    return (system, scenario.driver, scenario.v1, scenario.x1, scenario.length,
            scenario.horizon_for(system))


def build_union(system: str, scenarios: Sequence[Scenario], tables, interventions=None, *,
                lc_decimals: int | None = 2) -> Model:
    """The model of ``system`` (``"human"``: :func:`~mcadas.adas.driver.build_human_dtmc`,
    ``"adas"``: :func:`~mcadas.adas.assist.build_adas_mdp`) explored from the initial states
    of all ``scenarios`` at once.  They must have equal :func:`union_key` and distinct
    ``v0``; state ``i`` (an initial state) is that of ``scenarios[i]``.  With one scenario
    this is the model the single builder makes."""
    from .assist import _adas_rules, _mdp
    from .driver import (
        HUMAN_VARIABLES,
        _explore,
        _human_rules,
        _labels,
        _transition_matrix,
        _valuations,
        _with_layer_hint,
    )

    scenarios = list(scenarios)
    if not scenarios:
        raise InvalidArgumentError("build_union needs at least one scenario",
                                   parameter="scenarios")
    keys = {union_key(s, system) for s in scenarios}
    if len(keys) != 1:
        raise InvalidArgumentError("the scenarios of one union must differ only in v0",
                                   parameter="scenarios")
    v0s = [s.v0 for s in scenarios]
    if len(set(v0s)) != len(v0s):
        raise InvalidArgumentError("the scenarios of one union must have distinct v0",
                                   parameter="scenarios")
    k = len(v0s)
    if system == "human":
        R = _human_rules(scenarios[0], tables, lc_decimals=lc_decimals)
        E = _explore(R, v0s, chain=True)
        return _with_layer_hint(
            Dtmc(_transition_matrix(E, chain=True), initial_states=np.arange(k),
                 labels=_labels(E, R.length, k),
                 valuations=_valuations(E.states, HUMAN_VARIABLES)), E.states, R.horizon)
    if system != "adas":
        raise InvalidArgumentError(f"system must be 'human' or 'adas', got {system!r}",
                                   parameter="system")
    R, iv = _adas_rules(scenarios[0], tables, interventions, lc_decimals=lc_decimals)
    return _mdp(_explore(R, v0s), R, iv, k)


def reachable_sizes(model: Model, k: int) -> list[tuple[int, int, int]]:
    """``(states, choices, transitions)`` of the part of ``model`` reachable from each of the
    states ``0 .. k-1`` (compiled breadth-first searches on the state graph)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order

    P = model.transitions
    gs = model.group_starts
    # the state graph on the matrix's own arrays (the rows of a state are contiguous;
    # repeated successors do not matter to a search), float64 so that the searches
    # below take it without a conversion each
    ptr = P.indptr[gs]
    G = sp.csr_matrix((np.ones(P.nnz), P.indices, ptr), shape=(model.n_states,) * 2)
    choices = np.diff(gs)
    entries = np.diff(ptr).astype(np.int64)
    out = []
    for i in range(k):
        reach = breadth_first_order(G, i, directed=True, return_predecessors=False)
        out.append((int(reach.size), int(choices[reach].sum()), int(entries[reach].sum())))
    return out


def per_state(node) -> bool:
    """Whether a parsed property has per-state values that do not depend on which states are
    initial: a ``P`` or ``R`` query (or bound) over a plain path formula (no conditional,
    no nested path formula as in LTL, no nested operator, no filter, multi-objective or
    steady-state operator)."""
    from ..pctl import ast as A

    if not isinstance(node, (A.ProbOp, A.RewardOp)):
        return False
    path = node.path
    plain: tuple[type, ...] = ((A.Eventually, A.Globally, A.Until, A.WeakUntil, A.Release,
                                A.Next) if isinstance(node, A.ProbOp)
                               else (A.Eventually, A.Cumulative, A.Instantaneous))
    if not isinstance(path, plain):
        return False
    for x in A.iter_nodes(path):
        if x is path:
            continue
        if isinstance(x, (A.PathFormula, A.Filter, A.Multi, A.SteadyOp, A.ProbOp,
                          A.RewardOp)):
            return False
    return True

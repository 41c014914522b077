"""The PCTL model checker: walks the AST, turns state formulas into masks (via
:func:`mcadas.pctl.expr.evaluate`) and path formulas into calls of the formula-free engine.

Semantics follow PRISM/Storm: on an MDP a bound without min/max is universal
(``P>=p`` compares Pmin, ``P<=p`` compares Pmax); ``P=?`` needs ``Pmin``/``Pmax``; with
several initial states a numeric query reports the range and a boolean one holds if it holds
in all of them.
"""

from __future__ import annotations

import operator
import time
from functools import partial, singledispatch
from typing import Callable

import numpy as np

from .. import engine
from ..engine.env import SolverEnv, resolve_env
from ..engine.exact import EXACT_LIMIT, exact_next, exact_probability, exact_until
from ..engine.result import Accuracy, NumericResult, weakest
from ..errors import PropertyError, UndecidedError, UnsupportedError
from ..results import CheckResult
from . import ast as A
from .expr import evaluate, evaluate_constant
from .multi import check_multi
from .objectives import path_objective as _path_objective
from .objectives import reward_dimensions
from .objectives import step_window as _step_window
from .objectives import steps as _steps

__all__ = ["check_property", "Checker"]


class Checker:
    """Checks properties on one model.  ``constants`` resolve identifiers that are neither
    variables nor labels; ``env`` holds solver settings."""

    def __init__(self, model, *, constants=None, env: SolverEnv | None = None,
                 scheduler: bool = False, lex_tolerance: float = 0.0, progress=None):
        self.model = model
        #: ``progress(done, total)`` for long engine runs (reward-bounded epochs), or None
        self.progress = progress
        #: ``multilex(...)``: how far the first objective may be from its optimum
        self.lex_tolerance = float(lex_tolerance)
        self.constants = dict(constants or {})
        self.env = resolve_env(env)
        self.want_scheduler = scheduler
        self._provenance: list[NumericResult] = []

    # -------------------------------------------------------------- public entry
    def evaluate(self, node: A.Expr) -> tuple[NumericResult, object]:
        """The property's per-state result and its value.

        The :class:`~mcadas.engine.result.NumericResult` holds the per-state values (and
        bounds) of the top formula, with accuracy, method, iterations and notes combined
        over every operator the property used; the value is the one at the initial states
        (the range over several, a boolean that holds in all of them) or the filter's.
        """
        self._provenance = []
        model = self.model
        init = model.initial_states
        value: object
        if isinstance(node, (A.Multi, A.MultiLex)):
            raise UnsupportedError(f"{type(node).__name__.lower()}(...) has no per-state "
                                   f"values: check it with Checker.check or mcadas.check")
        if isinstance(node, A.Filter):
            vals = self._values(node.prop, top=True)
            value = self._filter(node, vals.values)
            per_state = vals
        else:
            per_state = self._values(node, top=True)
            v = per_state.values
            if v.dtype == np.bool_:
                value = bool(v[init].all())
            else:
                iv = v[init]
                value = float(iv[0]) if iv.size == 1 else (float(iv.min()), float(iv.max()))
        prov = self._provenance or [per_state]
        combined = NumericResult(
            per_state.values, per_state.lower, per_state.upper,
            weakest(*(p.accuracy for p in prov)),
            "+".join(dict.fromkeys(p.method for p in prov)),
            sum(p.iterations for p in prov),
            per_state.scheduler if self.want_scheduler else None,
            tuple(n for p in prov for n in p.notes))
        #: bounds of a filter(...) value (CheckResult.value_bounds), None otherwise
        self.last_value_bounds = self.value_bounds(node, per_state)
        return combined, value

    def check(self, node: A.Expr, text: str | None = None) -> CheckResult:
        """:meth:`evaluate` as a :class:`~mcadas.results.CheckResult` (as
        :func:`mcadas.check` builds it)."""
        t0 = time.perf_counter()
        if isinstance(node, A.MultiLex):   # results of their own (fronts, vertices, memory)
            from .lexicographic import check_multilex
            return check_multilex(self, node, text)
        if isinstance(node, A.Multi):
            return check_multi(self, node, text)
        r, value = self.evaluate(node)
        return CheckResult.from_numeric(text if text is not None else str(node), r, value,
                                        states=self.model.n_states,
                                        initial_states=self.model.initial_states,
                                        time_s=time.perf_counter() - t0,
                                        value_bounds=self.last_value_bounds)

    def evaluate_many(self, nodes, *, errors: str = "raise", texts=None) -> list:
        """:meth:`evaluate` for several properties: ``(result, value, seconds)`` per node
        (a ``multi(...)`` query gives its CheckResult, named by ``texts``).

        Plain reachability queries ``P=? [F phi]`` with the same min/max are answered
        together by one batched backward pass when the model's only cycles are self-loops
        (e.g. the liveness deadlines T = 16..26 of the ADAS models).  With
        ``errors="return"`` a property that cannot be checked yields its exception in place
        of a result."""
        out: list = [None] * len(nodes)
        groups: dict = {}
        if not self.want_scheduler and not getattr(self.model, "is_interval", False):
            for i, node in enumerate(nodes):
                if (isinstance(node, A.ProbOp) and node.bound is None
                        and isinstance(node.path, A.Eventually) and node.path.bound is None
                        and not any(isinstance(x, (A.ProbOp, A.RewardOp, A.SteadyOp,
                                                   A.Filter, A.Multi))
                                    for x in A.iter_nodes(node.path.operand))):
                    groups.setdefault(node.opt if self.model.is_mdp else None, []).append(i)
        # the largest group first: it builds the model's layer plan, which a single query
        # then shares (the same pass as its own acyclic solve, bit for bit)
        for opt, idx in sorted(groups.items(), key=lambda g: -len(g[1])):
            if self.model.is_mdp and opt is None:
                continue
            if len(idx) < 2 and not engine.has_layer_plan(self.model):
                continue
            t0 = time.perf_counter()
            masks, ok = [], []
            for i in idx:
                try:
                    masks.append(self._mask(nodes[i].path.operand))
                    ok.append(i)
                except Exception:  # noqa: BLE001 - checked alone below, with its error
                    pass
            if len(ok) < 2 and not engine.has_layer_plan(self.model):
                continue
            idx = ok
            r = engine.reachability_probabilities_many(self.model, np.stack(masks, axis=1),
                                                       opt=opt)
            if r is None:
                continue
            dt = (time.perf_counter() - t0) / len(idx)
            init = self.model.initial_states
            for j, i in enumerate(idx):
                v = r.values[:, j]
                iv = v[init]
                val = float(iv[0]) if iv.size == 1 else (float(iv.min()), float(iv.max()))
                out[i] = (r.replace(values=v, lower=v, upper=v), val, dt, None)
        for i, node in enumerate(nodes):
            if out[i] is None:
                t0 = time.perf_counter()
                try:
                    if isinstance(node, (A.Multi, A.MultiLex)):   # a CheckResult of its own
                        out[i] = self.check(node, None if texts is None else texts[i])
                        continue
                    r, value = self.evaluate(node)
                    out[i] = (r, value, time.perf_counter() - t0, self.last_value_bounds)
                except Exception as e:  # noqa: BLE001
                    if errors == "raise":
                        raise
                    out[i] = e
        return out

    def check_many(self, nodes, texts=None, *, errors: str = "raise"):
        """:meth:`evaluate_many` as :class:`~mcadas.results.CheckResult` objects."""
        texts = list(texts) if texts is not None else [str(n) for n in nodes]
        model = self.model
        return [o if isinstance(o, (Exception, CheckResult)) else CheckResult.from_numeric(
                    t, o[0], o[1], states=model.n_states,
                    initial_states=model.initial_states, time_s=o[2], value_bounds=o[3])
                for t, o in zip(texts, self.evaluate_many(nodes, errors=errors,
                                                          texts=texts))]

    # -------------------------------------------------------------- dispatch
    def _values(self, node: A.Expr, top: bool = False) -> NumericResult:
        if isinstance(node, (A.ProbOp, A.RewardOp, A.SteadyOp)):
            out = _operator(node, self)
            self._provenance.append(out)
            return out
        if isinstance(node, A.Multi):
            raise UnsupportedError("multi(...) is supported only at the top of a property")
        if isinstance(node, A.Filter):
            if not top:
                raise UnsupportedError("filter(...) is supported only at the top of a "
                                       "property")
        mask = self._mask(node, allow_numeric=top)
        return NumericResult(mask)

    def _nested(self, node: A.Expr) -> np.ndarray:
        if isinstance(node, A.Filter):
            raise UnsupportedError("filter(...) inside a formula is not supported")
        return self._values(node).values

    def _mask(self, node: A.Expr, allow_numeric: bool = False) -> np.ndarray:
        v = evaluate(node, self.model, self.constants, nested=self._nested)
        if v.dtype != np.bool_ and not allow_numeric:
            raise PropertyError(f"'{node}' is not a state formula (it has numeric values); "
                                f"expected a condition such as x=500")
        return v

    def constant(self, node: A.Expr):
        return evaluate_constant(node, self.constants)

    # -------------------------------------------------------------- filters
    #: filter operators monotone in every state's value: the filter of the per-state lower
    #: (upper) bounds bounds the filter's value
    _MONOTONE_FILTERS = ("min", "max", "sum", "avg", "first", "state")

    def value_bounds(self, node: A.Expr, result) -> tuple | None:
        """Guaranteed bounds of a ``filter(...)`` property's value from the per-state
        bounds of ``result`` (``(None, None)`` if the filter's value has no scalar bounds);
        None for any other property (its value is read at the initial states)."""
        if not isinstance(node, A.Filter):
            return None
        if (node.op not in self._MONOTONE_FILTERS or result.lower is None
                or result.upper is None or np.asarray(result.values).dtype == np.bool_):
            return (None, None)
        return (self._filter(node, np.asarray(result.lower, dtype=float)),
                self._filter(node, np.asarray(result.upper, dtype=float)))

    def _filter(self, node: A.Filter, values: np.ndarray):
        states = (np.ones(self.model.n_states, bool) if node.states is None
                  else self._mask(node.states))
        if not states.any():
            raise PropertyError(f"filter states '{node.states}' are empty")
        v = values[states]
        idx = np.flatnonzero(states)
        op = node.op
        is_bool = values.dtype == np.bool_
        if op in ("forall", "exists") and not is_bool:
            raise PropertyError(f"filter({op}, ...) needs a boolean property")
        if op in ("min", "max", "sum", "avg", "argmin", "argmax", "range") and is_bool:
            raise PropertyError(f"filter({op}, ...) needs a numeric property")
        if op == "min":
            return float(v.min())
        if op == "max":
            return float(v.max())
        if op == "sum":
            return float(v.sum())
        if op == "avg":
            return float(v.mean())
        if op == "count":
            return int(np.count_nonzero(v))
        if op == "forall":
            return bool(v.all())
        if op == "exists":
            return bool(v.any())
        if op == "first":
            x = v[0]
            return bool(x) if is_bool else float(x)
        if op == "range":
            return (float(v.min()), float(v.max()))
        if op in ("argmin", "argmax"):
            t = v.min() if op == "argmin" else v.max()
            return [int(i) for i in idx[v == t]]
        if op == "state":
            if idx.size != 1:
                raise PropertyError(f"filter(state, ...) needs exactly one state, got "
                                    f"{idx.size}")
            x = v[0]
            return bool(x) if is_bool else float(x)
        if op in ("print", "printall"):
            sel = idx if op == "printall" or is_bool is False else idx[v]
            return {int(i): (bool(values[i]) if is_bool else float(values[i])) for i in sel}
        raise UnsupportedError(f"filter operator {op!r} is not supported")  # pragma: no cover


# ------------------------------------------------------------------ operator handlers
def _opt_for(node, model):
    """min/max for the engine; universal quantification for bounds without min/max."""
    if node.nature is not None:
        kind = "R" if isinstance(node, A.RewardOp) else "P"
        raise UnsupportedError(f"{kind}{node.opt}{node.nature} is for interval MDPs (scheduler "
                               f"first, then the resolution of the intervals); this model has "
                               f"no intervals: use {kind}{node.opt}=?")
    if not model.is_mdp:
        return None
    if node.opt is not None:
        return node.opt
    if node.bound is None:
        kind = "R" if isinstance(node, A.RewardOp) else "P"
        raise UnsupportedError(f"{kind}=? on an MDP needs {kind}min=? or {kind}max=?: the value "
                               f"depends on the scheduler")
    # PRISM: P>=p / P>p must hold for all schedulers -> compare the minimum
    return "min" if node.bound.op in (">", ">=") else "max"


#: relative rounding error allowed for an exact (direct) result: comparisons closer than
#: this to their threshold are decided in rational arithmetic (or reported undecided)
ROUNDING = 2.0 ** -40

_CMP = {"<": (np.less, operator.lt), "<=": (np.less_equal, operator.le),
        ">": (np.greater, operator.gt), ">=": (np.greater_equal, operator.ge)}


def _compare(vals: NumericResult, bound: A.Bound, checker: Checker, *,
             probability: bool = False, node: A.Expr | None = None,
             exact: Callable[[np.ndarray], list | None] | None = None,
             rounding: bool = True) -> NumericResult:
    """The truth of ``value op p`` per state, never decided by rounding: where the value
    lies within its error bound of ``p`` (``[lower, upper]``, widened by the rounding of a
    direct method) the state's value is recomputed in rational arithmetic by ``exact``
    (states -> Fractions, or None when it cannot), else UndecidedError names the state."""
    p = checker.constant(bound.value)
    if isinstance(p, bool):
        raise PropertyError(f"bound {bound} must be a number")
    if probability and not 0.0 <= p <= 1.0:
        raise PropertyError(f"probability bound {bound} is {p}, outside [0, 1]")
    cmp, cmp_exact = _CMP[bound.op]
    v = vals.values
    res = cmp(v, p)
    notes = vals.notes
    if vals.accuracy == Accuracy.ESTIMATED or not rounding:
        # estimates carry no bounds; interval (robust) models have no exact resolver yet, so
        # their comparisons stay as before: by the value, with a note near the threshold
        if not rounding and (cmp(vals.lower, p) != cmp(vals.upper, p)).any():
            k = int(np.count_nonzero(cmp(vals.lower, p) != cmp(vals.upper, p)))
            notes = notes + (f"{k} state(s) have values within numerical error of the bound "
                             f"{p}",)
        return NumericResult(res, accuracy=vals.accuracy, method=vals.method,
                             iterations=vals.iterations, scheduler=vals.scheduler,
                             notes=notes)
    finite = np.isfinite(v)
    rad = np.where(finite, ROUNDING * np.maximum(np.abs(np.where(finite, v, 0.0)), abs(p)),
                   0.0)
    if probability:  # 0 and 1 come from the graph precomputation: no rounding
        rad = np.where((v == 0) | (v == 1), 0.0, rad)
    with np.errstate(invalid="ignore"):
        lo, up = vals.lower - rad, vals.upper + rad
        t_lo, t_up = cmp(lo, p), cmp(up, p)
    open_ = t_lo != t_up
    if open_.any():
        states = np.flatnonzero(open_)
        got = exact(states) if exact is not None else None
        if got is None:
            s = int(states[0])
            what = f"'{node}'" if node is not None else f"the bound {bound}"
            raise UndecidedError(
                f"{what} is undecided at state {s}: the value {float(v[s])!r} lies within "
                f"its error bound [{float(lo[s])!r}, {float(up[s])!r}] of the threshold {p} "
                f"and exact arithmetic does not cover it (it covers X, and unbounded "
                f"U/F/G/W/R with at most {EXACT_LIMIT} undecided states)"
                + (f"; {states.size} such states" if states.size > 1 else ""),
                state=s, value=float(v[s]), threshold=float(p))
        q = exact_probability(p)
        res = res.copy()
        res[states] = [cmp_exact(x, q) for x in got]
        notes = notes + (f"{states.size} state(s) within rounding of the bound {p} decided "
                         f"in exact rational arithmetic",)
    return NumericResult(res, accuracy=vals.accuracy, method=vals.method,
                         iterations=vals.iterations, scheduler=vals.scheduler, notes=notes)


def _exact_path(path, opt, checker: Checker, states: np.ndarray, values: np.ndarray):
    """Exact values of a probability path formula at ``states`` (None if not covered)."""
    model = checker.model
    n_prov = len(checker._provenance)
    true = np.ones(model.n_states, bool)
    try:
        if isinstance(path, A.Next):
            return exact_next(model, checker._mask(path.operand), states, opt)
        if getattr(path, "bound", None) is not None:
            return None
        if isinstance(path, A.Eventually):
            return exact_until(model, true, checker._mask(path.operand), states, opt=opt,
                               values=values)
        if isinstance(path, A.Until):
            return exact_until(model, checker._mask(path.left), checker._mask(path.right),
                               states, opt=opt, values=values)
        # the duals: opposite optimisation, values 1 - x
        flip = _flip(opt)
        dual = None
        comp = 1.0 - values
        if isinstance(path, A.Globally):
            dual = exact_until(model, true, ~checker._mask(path.operand), states, opt=flip,
                               values=comp)
        elif isinstance(path, A.WeakUntil):
            a, b = checker._mask(path.left), checker._mask(path.right)
            dual = exact_until(model, a & ~b, ~a & ~b, states, opt=flip, values=comp)
        elif isinstance(path, A.Release):
            a, b = checker._mask(path.left), checker._mask(path.right)
            dual = exact_until(model, ~a, ~b, states, opt=flip, values=comp)
        return None if dual is None else [1 - x for x in dual]
    finally:
        # masks re-evaluated here must not count twice in the provenance
        del checker._provenance[n_prov:]


@singledispatch
def _operator(node, checker: Checker) -> NumericResult:  # pragma: no cover - dispatch table
    raise UnsupportedError(f"cannot check {type(node).__name__}")


@_operator.register
def _(node: A.ProbOp, checker: Checker) -> NumericResult:
    model = checker.model
    if getattr(model, "is_interval", False):
        return _robust(node, checker)
    opt = _opt_for(node, model)
    vals = _path_probabilities(node.path, opt, checker)
    if node.bound is not None:
        return _compare(vals, node.bound, checker, probability=True, node=node,
                        exact=lambda states: _exact_path(node.path, opt, checker, states,
                                                         vals.values))
    return vals


@_operator.register
def _(node: A.SteadyOp, checker: Checker) -> NumericResult:
    model = checker.model
    if model.is_mdp:
        raise UnsupportedError("S (steady-state) properties are supported on DTMCs only")
    phi = checker._mask(node.formula)
    vals = engine.steady_state_probabilities(model, phi, env=checker.env)
    return _compare(vals, node.bound, checker, probability=True, node=node) \
        if node.bound is not None else vals


@_operator.register
def _(node: A.RewardOp, checker: Checker) -> NumericResult:
    model = checker.model
    if getattr(model, "is_interval", False):
        return _robust(node, checker)
    opt = _opt_for(node, model)
    env = checker.env
    sched = checker.want_scheduler and model.is_mdp
    path = node.path
    state_rew: np.ndarray | None
    if node.steps:
        rew = np.ones(model.n_choices)
        state_rew = np.ones(model.n_states)
    else:
        name = _reward_name(node.reward, model)
        rew = engine.row_rewards(model, name)
        state_rew = None if name is None else model.rewards[name].state
        if name is None and model.rewards:
            key = "" if "" in model.rewards else next(iter(model.rewards))
            state_rew = model.rewards[key].state
    if isinstance(path, A.Eventually):
        if path.bound is not None:
            raise UnsupportedError("step-bounded reachability rewards (R [F<=k ...]) are "
                                   "not supported; use C<=k")
        target = checker._mask(path.operand)
        r = engine.reachability_rewards(model, rew, target, opt=opt, env=env, scheduler=sched)
    elif isinstance(path, A.Cumulative):
        if path.bound is None:
            r = engine.total_rewards(model, rew, opt=opt, env=env, scheduler=sched)
        else:
            k = _steps(checker.constant(path.bound), "C<=")
            r = engine.cumulative_rewards(model, rew, k, opt=opt, scheduler=sched, env=env)
    elif isinstance(path, A.Instantaneous):
        if state_rew is None:
            raise UnsupportedError("R [I=k] needs state rewards; the reward structure has "
                                   "only action rewards")
        k = _steps(checker.constant(path.time), "I=")
        r = engine.instantaneous_rewards(model, state_rew, k, opt=opt, scheduler=sched)
    elif isinstance(path, A.LongRun):
        if model.is_mdp:
            raise UnsupportedError("R [S] (long-run reward) is supported on DTMCs only")
        r = engine.long_run_rewards(model, rew, env=env)
    else:
        raise UnsupportedError(f"'{path}' is not a reward formula (use F phi, C<=k, C, I=k "
                               f"or S)")
    return _compare(r, node.bound, checker, node=node) if node.bound is not None else r


def _reward_name(reward, model):
    if reward is None:
        return None
    if isinstance(reward, int):
        names = list(model.rewards)
        if not 1 <= reward <= len(names):
            raise PropertyError(f"reward structure index {reward} out of range: the model has "
                                f"{len(names)}")
        return names[reward - 1]
    return reward


def _until(left, right, bound, opt, checker) -> NumericResult:
    model = checker.model
    env = checker.env
    sched = checker.want_scheduler and model.is_mdp
    if isinstance(bound, (A.RewardBound, A.BoundList)):
        return _reward_bounded(left, right, bound, opt, checker)
    window = _step_window(bound, checker)
    if window is None:
        return engine.until_probabilities(model, left, right, opt=opt, env=env,
                                          scheduler=sched)
    lo, k = window
    if k is not None and k < 0:
        z = np.zeros(model.n_states)
        return NumericResult(z, method="bounded")
    return engine.bounded_until_probabilities(
        model, left, right, k, opt=opt, lower_steps=lo, env=env, scheduler=sched)


def _reward_bounded(left, right, bound, opt, checker) -> NumericResult:
    """phi U psi with reward (and step) bounds: engine.reward_bounded (epoch unfolding)."""
    from ..engine.reward_bounded import reward_bounded_until_probabilities

    model = checker.model
    dims = reward_dimensions(bound, checker, _reward_name,
                             lambda name: engine.row_rewards(model, name))
    return reward_bounded_until_probabilities(model, left, right, dims, opt=opt,
                                              env=checker.env,
                                              scheduler=checker.want_scheduler,
                                              progress=checker.progress)


def _dual(vals: NumericResult) -> NumericResult:
    return NumericResult(1.0 - vals.values, 1.0 - vals.upper, 1.0 - vals.lower, vals.accuracy,
                         vals.method, vals.iterations, vals.scheduler, vals.notes)


def _flip(opt):
    return None if opt is None else ("max" if opt == "min" else "min")


def _path_probabilities(path, opt, checker: Checker) -> NumericResult:
    model = checker.model
    true = np.ones(model.n_states, bool)
    if isinstance(path, A.Next):
        psi = checker._mask(path.operand)
        return engine.next_probabilities(
            model, psi, opt=opt, scheduler=checker.want_scheduler and model.is_mdp)
    if isinstance(path, A.Eventually):
        return _until(true, checker._mask(path.operand), path.bound, opt, checker)
    if isinstance(path, A.Until):
        return _until(checker._mask(path.left), checker._mask(path.right), path.bound, opt,
                      checker)
    if isinstance(path, A.Globally):
        # G phi = !(F !phi): opposite optimisation, bounds swap
        phi = checker._mask(path.operand)
        return _dual(_until(true, ~phi, path.bound, _flip(opt), checker))
    if isinstance(path, A.WeakUntil):
        # a W b = !((a & !b) U (!a & !b))
        a, b = checker._mask(path.left), checker._mask(path.right)
        return _dual(_until(a & ~b, ~a & ~b, path.bound, _flip(opt), checker))
    if isinstance(path, A.Release):
        # a R b = !(!a U !b)
        a, b = checker._mask(path.left), checker._mask(path.right)
        return _dual(_until(~a, ~b, path.bound, _flip(opt), checker))
    if isinstance(path, A.Conditional):
        return _conditional(path, opt, checker)
    raise UnsupportedError(f"'{path}' is not a probability path formula")


def _conditional(path: A.Conditional, opt, checker: Checker) -> NumericResult:
    """P(goal | cond): on a DTMC per state for F a || F b (three solves); otherwise (MDPs,
    until and step-bounded objectives) at the initial states through the product with the
    objectives' automata (engine.conditional_mdp)."""
    model = checker.model
    g, c = path.path, path.condition
    if (not model.is_mdp and isinstance(g, A.Eventually) and isinstance(c, A.Eventually)
            and g.bound is None and c.bound is None):
        a = checker._mask(g.operand)
        b = checker._mask(c.operand)
        return engine.conditional_reachability(model, a, b, env=checker.env)
    from ..engine.conditional_mdp import conditional_probabilities
    goal = _path_objective(g, checker, "goal of a conditional query")
    cond = _path_objective(c, checker, "condition of a conditional query")
    r = conditional_probabilities(model, goal, cond, opt=opt, env=checker.env,
                                  scheduler=checker.want_scheduler and model.is_mdp)
    out = r.result
    if model.is_mdp and model.n_states > model.initial_states.size:
        out = out.replace(notes=out.notes + ("values only at the initial states (conditional "
                                             "on an MDP)",))
    return out


class _ValuesAdapter:
    """What :mod:`mcadas.pctl.robust` expects of ``Values``: ``Values(mask, ...)`` builds a
    :class:`NumericResult`, ``Values.of(result)`` takes the engine's as it is."""

    def __call__(self, *args, **kw) -> NumericResult:
        return NumericResult(*args, **kw)

    @staticmethod
    def of(result: NumericResult) -> NumericResult:
        return result


def _robust(node, checker):
    """P and R on interval models (:mod:`mcadas.pctl.robust`), with this module's helpers."""
    from types import SimpleNamespace

    from .robust import robust_operator

    h = SimpleNamespace(Values=_ValuesAdapter(), compare=partial(_compare, rounding=False),
                        step_window=_step_window,
                        dual=_dual,
                        reward_name=_reward_name, steps=_steps)
    return robust_operator(node, checker, h)


def check_property(model, node: A.Expr, *, text=None, constants=None, env=None,
                   scheduler=False) -> CheckResult:
    """Check one parsed property on a model."""
    return Checker(model, constants=constants, env=env, scheduler=scheduler).check(node, text)

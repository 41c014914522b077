"""Vectorised explicit-state construction of PRISM programs into :class:`Dtmc` / :class:`Mdp`.

How it works
------------
* Every variable gets a bit field of one ``int64`` (the first declared variable in the most
  significant bits); a state is one integer.  Programs needing more than 63 bits are refused.
* Exploration goes frontier by frontier (breadth first).  For a frontier, the variables are
  decoded into numpy columns, each command's guard is evaluated on the whole frontier at once
  and its updates produce the successors' packed integers; duplicates are removed with
  ``numpy.unique`` and looked up among the known states (sorted runs merged geometrically, or
  a direct table for small bit widths).
* Commands are indexed by the equalities in their guards (``s = 2 & lane = 1 & ...``): a
  decision tree on the variables that most commands test splits the frontier by value, so a
  generated file with thousands of commands costs a numpy pass per *group of states*, not per
  command.
* Synchronisation (parallel composition on shared actions): a command ``[a]`` of every module
  whose alphabet contains ``a``; probabilities multiply.  In a DTMC, all enabled choices of a
  state are merged uniformly (PRISM's rule; a warning says how many states overlap); in an MDP
  each enabled command or combination is one choice.

State order (documented, deterministic)
---------------------------------------
Initial states first (ascending packed value, i.e. lexicographic in declaration order), then
breadth-first discovery order: the successors of state 0 in the order of its choices and,
within a choice, of its updates (for a synchronised choice, the first module's update varying
slowest), then those of state 1, and so on.  Choices of a state: unlabelled commands (module
order, then command order), then for each action in order of first appearance in the file,
the enabled combinations in lexicographic order.  This is the order in which PRISM and Storm
explore a model, so unsynchronised models get the same state numbering.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .._memory import release_free_heap
from ..errors import PrismError, UnsupportedError
from ..models import Dtmc, IntervalModel, Mdp, Model, RewardModel, Valuations
from ..pctl import ast as A
from ..pctl.propfile import _coerce
from . import ast as P
from ._compile import CExpr, Compiler
from ._thin import (
    SPEC_MAX,
    SPEC_MIN,
    SPEC_PERIOD,
    THIN_BUDGET,
    THIN_CELLS,
    THIN_DEPTH,
    THIN_EVERY,
    THIN_MAX,
    Fallback,
    ThinPlan,
    _conjuncts,
    compile_thin,
    predict,
)

__all__ = ["BuildInfo", "PrismWarning", "build_program", "constant_values"]

PROB_TOLERANCE = 1e-6
MAX_COMBINATIONS = 200_000


class PrismWarning(UserWarning):
    """Overlapping DTMC commands, fixed deadlocks and similar PRISM warnings."""


# ----------------------------------------------------------------------------- constants
def constant_values(program: P.Program, given: Mapping[str, object] | None = None) -> dict:
    """Values of the program's constants (``given`` defines undefined ones and may override).

    Raises
    ------
    PrismError
        An undefined constant without a value (``pass --const N=...``), a type mismatch.
    """
    given = dict(given or {})
    values: dict[str, object] = {}
    comp = Compiler({}, values, {}, getattr(program, "_positions", {}), program.source)
    for c in program.constants:
        where = f"{program.source}:{c.pos.line}:{c.pos.column}" if c.pos else program.source
        if c.name in given:
            v = given[c.name]
        elif c.value is None:
            raise PrismError(f"{where}: constant {c.name} is not defined; pass --const "
                             f"{c.name}=... (or constants={{'{c.name}': ...}})")
        else:
            comp.constants = values
            e = comp.compile(c.value, c.pos)
            if not e.is_const:
                raise PrismError(f"{where}: constant {c.name} = {c.value} is not a constant "
                                 f"expression")
            v = e.const.item()
        try:
            values[c.name] = _coerce(c.name, c.type, v)
        except (ValueError, TypeError, ArithmeticError) as ex:   # PropertyError included
            raise PrismError(f"{where}: {ex}") from None
    return values


# ----------------------------------------------------------------------------- variables
@dataclass
class _Var:
    name: str
    kind: str          # "int" / "bool"
    low: int
    high: int
    init: int
    word: int = 0
    shift: int = 0
    bits: int = 1
    module: str | None = None

    @property
    def mask(self) -> int:
        return (1 << self.bits) - 1


# ----------------------------------------------------------------------------- commands
@dataclass
class _Cmd:
    """One command of one module, compiled."""

    id: int
    module: int
    module_name: str
    action: str | None
    source: P.Command
    eq: dict                         # var name -> required value (from guard conjuncts)
    residual: CExpr | None           # remaining guard (None: true)
    updates: list                    # [(prob CExpr, [(var, CExpr)])]
    assigned: frozenset = frozenset()


class _Program:
    """A program prepared for exploration: variables, compiled commands, the index."""

    def __init__(self, program: P.Program, constants: Mapping[str, object]):
        self.program = program
        self.source = program.source
        #: an interval model: some update has a probability interval [lo, hi]
        self.interval = any(getattr(u, "upper", None) is not None for m in program.modules
                            for c in m.commands for u in c.updates)
        self.constants = constant_values(program, constants)
        positions = getattr(program, "_positions", {})
        cc = Compiler({}, self.constants, program.formulas, positions, self.source)
        vars_: list[_Var] = []
        for v in program.globals:
            vars_.append(self._var(v, cc, None))
        for m in program.modules:
            for v in m.variables:
                vars_.append(self._var(v, cc, m.name))
        self.vars = vars_
        self.var = {v.name: v for v in vars_}
        # bit fields: words of at most 63 bits, variables in declaration order, the first
        # variable of a word in its most significant bits
        words: list[list[_Var]] = [[]]
        used = 0
        for var in vars_:
            if used + var.bits > 63:
                words.append([])
                used = 0
            words[-1].append(var)
            used += var.bits
        for w, vs in enumerate(words):
            total = 0
            for var in reversed(vs):
                var.word, var.shift = w, total
                total += var.bits
        self.n_words = len(words)
        self.bits = sum(v.bits for v in vars_)
        self.comp = Compiler({v.name: v.kind for v in vars_}, self.constants,
                             program.formulas, positions, self.source)
        self.cmds: list[_Cmd] = []
        for mi, m in enumerate(program.modules):
            for c in m.commands:
                g = self._guard_parts(c)
                ups = self._updates(c, m.name)
                if g is None:
                    continue
                assigned = frozenset(v.name for _, a in ups for v, _ in a)
                self.cmds.append(_Cmd(len(self.cmds), mi, m.name, c.action, c, g[0],
                                      _and(g[1]), ups, assigned))
        self.unlabelled = [c for c in self.cmds if c.action is None]
        self.actions = program.actions
        #: the synchronised transitions of the system: (label, [the commands of each
        #: taking part module with its action]), one choice group each; the label is the
        #: action after renaming, None when hidden
        self.patterns: list[tuple[str | None, list[list[_Cmd]]]] = []
        for label, parts in _system_patterns(program):
            per = [[c for c in self.cmds if c.action == a and c.module == mi]
                   for mi, a in parts]
            self.patterns.append((label, per))
            for i in range(len(per)):
                for j in range(i + 1, len(per)):
                    both = set().union(*(c.assigned for c in per[i])) & \
                        set().union(*(c.assigned for c in per[j]))
                    if both:
                        c = per[i][0].source
                        mi, mj = parts[i][0], parts[j][0]
                        raise self.comp.error(c.guard, f"modules {program.modules[mi].name} "
                                                       f"and {program.modules[mj].name} "
                                                       f"both update {min(both)} on "
                                                       f"action [{label or parts[i][1]}]",
                                              c.pos)

    def _var(self, v: P.Variable, cc: Compiler, module) -> _Var:
        if v.type == "bool":
            init = 0
            if v.init is not None:
                e = cc.compile(v.init, v.pos)
                if not e.is_const or e.kind != "bool":
                    raise cc.error(v.init, f"the initial value of {v.name} must be a boolean "
                                           f"constant expression", v.pos)
                init = int(bool(e.const))
            return _Var(v.name, "bool", 0, 1, init, bits=1, module=module)
        bounds = []
        for what, ex in (("lower bound", v.low), ("upper bound", v.high)):
            if ex is None:
                raise cc.error(None, f"integer variable {v.name} needs a range [low..high]",
                               v.pos)
            e = cc.compile(ex, v.pos)
            if not e.is_const or e.kind != "int":
                raise cc.error(ex, f"the {what} of {v.name} must be an integer constant "
                                   f"expression, got '{ex}'", v.pos)
            bounds.append(int(e.const))
        lo, hi = bounds
        if hi < lo:
            raise cc.error(v.low, f"variable {v.name} has an empty range [{lo}..{hi}]", v.pos)
        init = lo
        if v.init is not None:
            e = cc.compile(v.init, v.pos)
            if not e.is_const or e.kind != "int":
                raise cc.error(v.init, f"the initial value of {v.name} must be an integer "
                                       f"constant expression", v.pos)
            init = int(e.const)
            if not lo <= init <= hi:
                raise cc.error(v.init, f"the initial value {init} of {v.name} is outside its "
                                       f"range [{lo}..{hi}]", v.pos)
        return _Var(v.name, "int", lo, hi, init, bits=max(1, (hi - lo).bit_length()),
                    module=module)

    def _guard_parts(self, cmd: P.Command):
        """(eq dict, residual conjuncts) of a command's guard, or None if never true."""
        eq: dict[str, int] = {}
        rest = []
        never = False
        for conj in _conjuncts(cmd.guard):
            hit = self._equality(conj, cmd)
            if hit is None:
                e = self.comp.compile(conj, cmd.pos)
                if e.kind != "bool":
                    raise self.comp.error(conj, f"type error: the guard '{cmd.guard}' is not a "
                                                f"boolean", cmd.pos)
                if e.is_const:
                    never |= not bool(e.const)
                    continue
                rest.append(e)
                continue
            name, val = hit
            v = self.var[name]
            if not v.low <= val <= v.high or eq.get(name, val) != val:
                never = True
            eq[name] = val
        return None if never else (eq, rest)

    def _equality(self, conj, cmd):
        """``x = c``, ``c = x``, ``b``, ``!b`` for a variable and a constant -> (x, value)."""
        var = self.var
        if isinstance(conj, A.Ident) and conj.name in var and var[conj.name].kind == "bool":
            return conj.name, 1
        if isinstance(conj, A.Not) and isinstance(conj.operand, A.Ident) and \
                conj.operand.name in var and var[conj.operand.name].kind == "bool":
            return conj.operand.name, 0
        if isinstance(conj, A.BinOp) and conj.op == "=":
            for a, b in ((conj.left, conj.right), (conj.right, conj.left)):
                if isinstance(a, A.Ident) and a.name in var:
                    e = self.comp.compile(b, cmd.pos)
                    if e.is_const:
                        v = var[a.name]
                        if (v.kind == "bool") != (e.kind == "bool"):
                            raise self.comp.error(conj, f"type error: '{conj}' compares a "
                                                        f"boolean with a number", cmd.pos)
                        if e.kind == "double" and float(e.const) != int(e.const):
                            return a.name, v.high + 1      # never equal
                        return a.name, int(e.const)
        return None

    def _updates(self, cmd: P.Command, module: str):
        out = []
        for u in cmd.updates:
            if u.prob is None:
                p1 = CExpr("double", const=np.float64(1.0))
            else:
                p1 = self.comp.compile(u.prob, cmd.pos)
                if p1.kind == "bool":
                    raise self.comp.error(u.prob, f"type error: the probability '{u.prob}' is "
                                                  f"a boolean", cmd.pos)
            # the probability, or (lower, upper) of an interval [prob, upper]
            pe: CExpr | tuple[CExpr, CExpr] = p1
            if u.upper is not None:
                pu = self.comp.compile(u.upper, cmd.pos)
                if pu.kind == "bool":
                    raise self.comp.error(u.upper, f"type error: the probability bound "
                                                   f"'{u.upper}' is a boolean", cmd.pos)
                pe = (p1, pu)
            assigns = []
            seen = set()
            for name, ex in u.assignments:
                v = self.var.get(name)
                if v is None:
                    raise self.comp.error(ex, f"update of {name}, which is not a variable",
                                          cmd.pos)
                if name in seen:
                    raise self.comp.error(ex, f"variable {name} is assigned twice in one "
                                              f"update", cmd.pos)
                seen.add(name)
                if v.module is not None and v.module != module:
                    raise self.comp.error(ex, f"module {module} assigns variable {name} of "
                                              f"module {v.module}", cmd.pos)
                e = self.comp.compile(ex, cmd.pos)
                if v.kind == "bool" and e.kind != "bool":
                    raise self.comp.error(ex, f"type error: boolean variable {name} is "
                                              f"assigned '{ex}', a number", cmd.pos)
                if v.kind == "int" and e.kind != "int":
                    got = "a boolean" if e.kind == "bool" else "a double"
                    raise self.comp.error(ex, f"type error: integer variable {name} is "
                                              f"assigned '{ex}', which is {got}", cmd.pos)
                assigns.append((v, e))
            out.append((pe, assigns))
        return out


def _system_patterns(program: P.Program) -> list[tuple[str | None, tuple]]:
    """The labelled transitions of the composed system, as (label, ((module index, action),
    ...)): a transition of the system picks one enabled ``[action]`` command of each listed
    module (their product).  Without a ``system`` block (or with ``||`` alone), one pattern
    per action with every module whose alphabet has it (PRISM's default).  Otherwise the
    process-algebra semantics of PRISM's manual: ``A |[S]| B`` keeps A's and B's transitions
    whose label is not in S and pairs A's with B's on each label in S (a label in S that one
    side cannot do is blocked); ``||`` is ``|[common alphabet]|``, ``|||`` is ``|[]|``;
    ``/{a}`` makes a's transitions internal (label None), ``{a<-b}`` relabels a as b.
    Patterns are ordered: internal ones first, then by label in order of first appearance
    (renamed-to labels after the file's), in order of construction within a label."""
    mods = program.modules
    index = {m.name: i for i, m in enumerate(mods)}
    if program.system is None:
        return [(a, tuple((mi, a) for mi, m in enumerate(mods) if a in m.actions))
                for a in program.actions]

    def walk(e):
        if isinstance(e, P.SysModule):
            mi = index[e.name]
            return [(a, ((mi, a),)) for a in mods[mi].actions]
        if isinstance(e, P.SysHide):
            hidden = set(e.actions)
            return [(None if lab in hidden else lab, parts) for lab, parts in walk(e.operand)]
        if isinstance(e, P.SysRename):
            mp = dict(e.mapping)
            return [(None if lab is None else mp.get(lab, lab), parts)
                    for lab, parts in walk(e.operand)]
        sync = e.sync_set(mods)
        left, right = walk(e.left), walk(e.right)
        out = [p for p in left if p[0] is None or p[0] not in sync]
        out += [q for q in right if q[0] is None or q[0] not in sync]
        out += [(p[0], tuple(sorted(p[1] + q[1]))) for p in left if p[0] in sync
                for q in right if q[0] == p[0]]
        return out

    order = {a: k for k, a in enumerate(program.actions)}
    pats = walk(program.system)
    for lab, _ in pats:
        if lab is not None and lab not in order:
            order[lab] = len(order)
    return sorted(pats, key=lambda p: -1 if p[0] is None else order[p[0]])


def _and(parts: list[CExpr]) -> CExpr | None:
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    fs = [p.fn for p in parts]

    def f(c):
        out = fs[0](c)
        for g in fs[1:]:
            out = out & g(c)
        return out
    return CExpr("bool", f, vars=frozenset().union(*(p.vars for p in parts)))


# ----------------------------------------------------------------------------- the index
class _Node:
    """Decision tree over guard equalities: ``var`` splits into ``children[value]``; ``rest``
    holds commands without an equality on ``var``; leaves list commands to test directly."""

    __slots__ = ("checks", "children", "leaf", "rest", "var")

    def __init__(self):
        self.var = None
        self.children = {}
        self.rest = None
        self.leaf = []
        self.checks = []


LEAF_SIZE = 4
#: states per exploration step (a breadth-first level is split into chunks of this size)
CHUNK = 1 << 17


def _index(cmds: list[_Cmd], used=frozenset()) -> _Node:
    node = _Node()
    counts: dict[str, int] = {}
    if len(cmds) > LEAF_SIZE:
        for f in cmds:
            for k in f.eq:
                if k not in used:
                    counts[k] = counts.get(k, 0) + 1
    if not counts or max(counts.values()) < 2:
        node.leaf = cmds
        node.checks = [[(k, v) for k, v in f.eq.items() if k not in used] for f in cmds]
        return node
    best = max(counts.values())
    var = next(k for f in cmds for k in f.eq if counts.get(k) == best)
    node.var = var
    groups: dict[int, list[_Cmd]] = {}
    rest = []
    for f in cmds:
        if var in f.eq:
            groups.setdefault(f.eq[var], []).append(f)
        else:
            rest.append(f)
    sub = used | {var}
    node.children = {val: _index(fs, sub) for val, fs in sorted(groups.items())}
    node.rest = _index(rest, used) if rest else None
    return node


class _Cols(dict):
    """Lazily decoded variable columns of a batch of packed states (shape (m, words))."""

    def __init__(self, packed: np.ndarray, var: Mapping[str, _Var]):
        super().__init__()
        self.packed = packed
        self.var = var

    def raw(self, name):
        v = self.var[name]
        return (self.packed[:, v.word] >> v.shift) & v.mask

    def __missing__(self, name):
        v = self.var[name]
        raw = self.raw(name)
        col = raw.astype(bool) if v.kind == "bool" else raw + v.low
        self[name] = col
        return col


def _choice_rewards(by_act, r_grp, r_src, packed, var, group_action, dead_group):
    """Transition rewards of one reward structure per choice row: row ``k`` belongs to
    command group ``r_grp[k]`` and leaves state row ``r_src[k]`` of ``packed``; the group's
    action selects the reward items (none for the deadlock group)."""
    r = np.zeros(r_grp.size)
    for gi in np.unique(r_grp).tolist():
        items = by_act.get(group_action[gi]) if gi != dead_group else None
        if not items:
            continue
        sel = np.flatnonzero(r_grp == gi)
        r[sel] = _reward_value(items, _Cols(packed[r_src[sel]], var), sel.size)
    return r


def _enabled(node: _Node, idx: np.ndarray, frontier: _Cols, out: dict, var):
    """Fill ``out[cmd.id] = frontier positions where the command is enabled``."""
    if idx.size == 0:
        return
    if node.var is None:
        if not node.leaf:
            return
        sub = _Cols(frontier.packed[idx], var)
        for f, checks in zip(node.leaf, node.checks):
            mask = None
            for k, val in checks:
                m = sub.raw(k) == (val - var[k].low)
                mask = m if mask is None else mask & m
            if f.residual is not None:
                r = f.residual.fn(sub)
                r = np.broadcast_to(r, idx.shape) if np.ndim(r) == 0 else r
                mask = r if mask is None else mask & r
            sel = idx if mask is None else idx[mask]
            if sel.size:
                out[f.id] = sel
        return
    v = var[node.var]
    vals = frontier.raw(node.var)[idx] + v.low
    if len(node.children) <= 3:
        for val, child in node.children.items():
            _enabled(child, idx[vals == val], frontier, out, var)
    else:
        order = np.argsort(vals, kind="stable")
        sv = vals[order]
        keys = np.fromiter(node.children.keys(), np.int64, len(node.children))
        lo = np.searchsorted(sv, keys, "left")
        hi = np.searchsorted(sv, keys, "right")
        children = list(node.children.values())
        for i in np.flatnonzero(hi > lo).tolist():
            _enabled(children[i], idx[order[lo[i]:hi[i]]], frontier, out, var)
    if node.rest is not None:
        _enabled(node.rest, idx, frontier, out, var)


# ----------------------------------------------------------------------------- known states
_MIX = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9,
                 0xD6E8FEB86659FD93, 0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53],
                dtype=np.uint64)


def _keys(packed: np.ndarray) -> np.ndarray:
    """One int64 key per state: the word itself, or a 64-bit mix of the words."""
    if packed.shape[1] == 1:
        return packed[:, 0]
    u = packed.view(np.uint64)
    h = np.zeros(packed.shape[0], np.uint64)
    with np.errstate(over="ignore"):
        for w in range(packed.shape[1]):
            h ^= u[:, w] * _MIX[w % _MIX.size] + np.uint64(w)
            h ^= h >> np.uint64(31)
            h *= _MIX[(w + 3) % _MIX.size]
    return h.view(np.int64)


class _Known:
    """Key -> state id: a direct table for narrow single-word states, else sorted runs
    merged geometrically (amortised O(n log n))."""

    DIRECT_BITS = 24

    def __init__(self, bits: int, words: int):
        self.direct = None
        if words == 1 and bits <= self.DIRECT_BITS:
            self.direct = np.full(1 << bits, -1, np.int32)
        self.runs: list[tuple[np.ndarray, np.ndarray]] = []

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        if self.direct is not None:
            return self.direct[keys].astype(np.int64)
        out = np.full(keys.size, -1, np.int64)
        for rk, rid in self.runs:
            pos = np.searchsorted(rk, keys)
            pos[pos == rk.size] = 0
            hit = rk[pos] == keys
            out[hit] = rid[pos[hit]]
        return out

    def add(self, keys: np.ndarray, ids: np.ndarray) -> None:
        ids = ids.astype(np.int32) if ids.size and ids.max() < _INT32 else ids
        if self.direct is not None:
            self.direct[keys] = ids
            return
        order = np.argsort(keys)
        self.runs.append((keys[order], ids[order]))
        while len(self.runs) >= 2 and self.runs[-2][0].size <= 2 * self.runs[-1][0].size:
            (k1, i1), (k2, i2) = self.runs[-2], self.runs[-1]
            self.runs[-2:] = [_merge(k1, i1, k2, i2)]


def _merge(k1, i1, k2, i2):
    """Two sorted runs of distinct keys (with their ids) merged into one, in linear memory."""
    n = k1.size + k2.size
    pos = np.searchsorted(k1, k2)
    pos += np.arange(k2.size)                 # where k2's keys land in the merged run
    k = np.empty(n, k1.dtype)
    i = np.empty(n, np.result_type(i1, i2))
    other = np.ones(n, bool)
    other[pos] = False
    k[pos] = k2
    i[pos] = i2
    k[other] = k1
    i[other] = i1
    return k, i


class _States:
    """The packed rows of all states found so far, by id: one-word states as the pieces
    added (joined once at the end, without a grown copy), wider ones in one array grown by
    doubling (read during exploration: the general step's collision check)."""

    def __init__(self, words: int):
        self.pieces: list | None = [] if words == 1 else None
        self.data = np.zeros((0 if words == 1 else 1024, words), np.int64)
        self.n = 0

    def extend(self, rows: np.ndarray):
        need = self.n + rows.shape[0]
        if self.pieces is not None:
            self.pieces.append(rows)
            self.n = need
            return
        if need > self.data.shape[0]:
            cap = max(need, 2 * self.data.shape[0])
            new = np.zeros((cap, self.data.shape[1]), np.int64)
            new[:self.n] = self.data[:self.n]
            self.data = new
        self.data[self.n:need] = rows
        self.n = need

    def rows(self) -> np.ndarray:
        """All rows (once: the pieces are freed as they are joined)."""
        if self.pieces is not None:
            self.data = _join(self.pieces, np.int64) if self.pieces else \
                np.zeros((0, 1), np.int64)
            self.pieces = None
        return self.data[:self.n]


# ----------------------------------------------------------------------------- build
@dataclass
class BuildInfo:
    """What the builder noticed: overlapping DTMC states, deadlocks, levels, time."""

    n_levels: int = 0
    n_overlapping: int = 0
    n_deadlocks: int = 0
    seconds: float = 0.0
    warnings: list = field(default_factory=list)


def _initial_states(prog: _Program) -> np.ndarray:
    W = prog.n_words
    init = prog.program.init
    if init is None:
        s = np.zeros((1, W), np.int64)
        for v in prog.vars:
            s[0, v.word] |= (v.init - v.low) << v.shift
        return s
    e = prog.comp.compile(init)
    if e.kind != "bool":
        raise prog.comp.error(init, "the init ... endinit block must be a boolean expression")
    sizes = [v.high - v.low + 1 for v in prog.vars]
    total = 1
    for n in sizes:
        total *= n
    if total > 50_000_000:
        raise UnsupportedError(f"{prog.source}: init ... endinit ranges over {total:,} "
                               f"valuations; mcadas enumerates at most 50,000,000")
    found = []
    chunk = 1 << 20
    for start in range(0, total, chunk):
        flat = np.arange(start, min(total, start + chunk), dtype=np.int64)
        packed = np.zeros((flat.size, W), np.int64)
        rem = flat
        for v, n in zip(reversed(prog.vars), reversed(sizes)):
            packed[:, v.word] |= (rem % n) << v.shift
            rem = rem // n
        m = e.fn(_Cols(packed, prog.var))
        m = np.broadcast_to(m, (flat.size,)) if np.ndim(m) == 0 else m
        found.append(packed[m])
    out = np.concatenate(found)
    if out.shape[0] == 0:
        raise prog.comp.error(init, "the init ... endinit block is not satisfied by any state")
    return out      # enumeration order is lexicographic in declaration order


class _Updates:
    """A command's updates evaluated on its enabled states: probabilities and new rows."""

    __slots__ = ("probs", "targets")

    def __init__(self, probs, targets):
        self.probs = probs
        self.targets = targets


def _prob_values(prog, cmd, packed, pe, sub, n):
    if pe.is_const:
        pc = float(pe.const)
        if pc < 0:
            raise _state_error(prog, cmd, packed, 0, f"the update probability {pc!r} is "
                                                     f"negative")
        return np.full(n, pc)
    p = np.broadcast_to(np.asarray(pe.fn(sub), np.float64), (n,))
    if (p < 0).any():
        k = int(np.flatnonzero(p < 0)[0])
        raise _state_error(prog, cmd, packed, k, f"the update probability "
                                                 f"{float(p[k])!r} is negative")
    return p


def _const_plan(prog: _Program, cmd: _Cmd):
    """Per update: the constant assignments folded into one (clear, set) pair of word masks
    (shape (W,)), so a thin level pays two numpy operations for them instead of five per
    variable; the other assignments as (var, expr).  None (the general path, which reports
    the error) when a constant is outside its variable's range or a variable is assigned
    twice in one update."""
    plan = []
    for pe, assigns in cmd.updates:
        names = [v.name for v, _ in assigns]
        if len(set(names)) != len(names):
            return None
        clear = np.full(prog.n_words, -1, np.int64)
        setb = np.zeros(prog.n_words, np.int64)
        n_const = 0
        rest = []
        for v, e in assigns:
            if e.is_const:
                val = int(e.const)
                if not v.low <= val <= v.high:
                    return None
                clear[v.word] &= ~(v.mask << v.shift)
                setb[v.word] |= (val - v.low) << v.shift
                n_const += 1
            else:
                rest.append((v, e, ~(v.mask << v.shift)))
        plan.append((pe, bool(assigns), (clear, setb) if n_const else None, rest))
    return plan, _const_sum(cmd)


def _const_sum(cmd: _Cmd) -> float | None:
    """The sum of the update probabilities when they are all constants (summed as the
    per-state arrays would be), else None."""
    total = 0.0
    for pe, _ in cmd.updates:
        if not pe.is_const:
            return None
        total = total + float(pe.const)
    return total


def _evaluate_updates(prog: _Program, cmd: _Cmd, packed: np.ndarray) -> _Updates:
    """Probabilities (n,) per update, or (n, 2) lower/upper bounds in an interval model."""
    if not prog.interval:
        plans = prog.__dict__.setdefault("_const_plans", {})
        if cmd.id not in plans:
            plans[cmd.id] = _const_plan(prog, cmd)
        plan = plans[cmd.id]
        if plan is not None:
            return _evaluate_planned(prog, cmd, packed, *plan)
    sub = _Cols(packed, prog.var)
    n = packed.shape[0]
    interval = prog.interval
    # sums of the update probabilities: a number while they are constants, else per state
    total: float | np.ndarray = 0.0
    total_hi: float | np.ndarray = 0.0
    probs, targets = [], []
    for pe, assigns in cmd.updates:
        if isinstance(pe, tuple):
            lo = _prob_values(prog, cmd, packed, pe[0], sub, n)
            hi = _prob_values(prog, cmd, packed, pe[1], sub, n)
            bad = lo > hi
            if bad.any():
                k = int(np.flatnonzero(np.broadcast_to(bad, (n,)))[0])
                raise _state_error(prog, cmd, packed, k, f"the probability interval "
                                                         f"[{float(lo[k])!r}, {float(hi[k])!r}]"
                                                         f" is empty")
            p = np.column_stack([lo, hi])
        else:
            p = _prob_values(prog, cmd, packed, pe, sub, n)
            if interval:
                p = np.column_stack([p, p])
        if interval:
            total = total + p[:, 0]
            total_hi = total_hi + p[:, 1]
        else:
            total = total + p
        tgt = packed.copy() if assigns else packed
        for v, e in assigns:
            val: int | np.ndarray
            if e.is_const:
                val = int(e.const)
                if not v.low <= val <= v.high:
                    raise _state_error(prog, cmd, packed, 0,
                                       f"variable {v.name} gets the value {val} outside its "
                                       f"range [{v.low}..{v.high}]")
            else:
                val = _assigned_values(prog, cmd, packed, v, e, sub, n)
            w = tgt[:, v.word]
            tgt[:, v.word] = (w & ~(v.mask << v.shift)) | ((val - v.low) << v.shift)
        probs.append(p)
        targets.append(tgt)
    if interval:
        bad = ~((np.broadcast_to(total, (n,)) <= 1.0 + PROB_TOLERANCE)
                & (np.broadcast_to(total_hi, (n,)) >= 1.0 - PROB_TOLERANCE))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            lo_k = float(np.broadcast_to(total, (n,))[k])
            hi_k = float(np.broadcast_to(total_hi, (n,))[k])
            raise _state_error(prog, cmd, packed, k, f"the update probability intervals admit "
                                                     f"no distribution (lower bounds sum to "
                                                     f"{lo_k!r}, upper bounds to {hi_k!r})")
        return _Updates(probs, targets)
    _check_sum(prog, cmd, packed, total)
    return _Updates(probs, targets)


def _assigned_values(prog, cmd: _Cmd, packed: np.ndarray, v, e, sub, n: int) -> np.ndarray:
    """The values update expression ``e`` assigns to variable ``v`` in each of the ``n``
    states; the error names the first state where one falls outside the variable's range."""
    val = np.asarray(e.fn(sub), np.int64)
    bad = (val < v.low) | (val > v.high)
    if bad.any():
        k = int(np.flatnonzero(np.broadcast_to(bad, (n,)))[0])
        vk = int(np.broadcast_to(val, (n,))[k])
        raise _state_error(prog, cmd, packed, k,
                           f"variable {v.name} gets the value {vk} outside its "
                           f"range [{v.low}..{v.high}]")
    return val


def _check_sum(prog, cmd: _Cmd, packed: np.ndarray, total) -> None:
    """A command's update probabilities must sum to 1 in every state (``total``: a scalar when
    they do not depend on the state); the error names the first state where they do not."""
    tot = np.asarray(total)
    if tot.ndim == 0:
        if not abs(float(tot) - 1.0) <= PROB_TOLERANCE:
            raise _state_error(prog, cmd, packed, 0, f"the update probabilities sum to "
                                                     f"{float(tot)!r}, not 1")
        return
    bad = ~(np.abs(tot - 1.0) <= PROB_TOLERANCE)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise _state_error(prog, cmd, packed, k, f"the update probabilities sum to "
                                                 f"{float(tot[k])!r}, not 1")


def _evaluate_planned(prog, cmd, packed, plan, const_sum) -> _Updates:
    """:func:`_evaluate_updates` of a DTMC/MDP command with a :func:`_const_plan`: the same
    probabilities and rows, the same checks."""
    sub = _Cols(packed, prog.var)
    n = packed.shape[0]
    total: float | np.ndarray = 0.0
    probs, targets = [], []
    for pe, any_assign, const, rest in plan:
        p = _prob_values(prog, cmd, packed, pe, sub, n)
        if const_sum is None:
            total = total + p
        if const is not None:
            tgt = (packed & const[0]) | const[1]
        else:
            tgt = packed.copy() if any_assign else packed
        for v, e, keep in rest:
            val = _assigned_values(prog, cmd, packed, v, e, sub, n)
            tgt[:, v.word] = (tgt[:, v.word] & keep) | ((val - v.low) << v.shift)
        probs.append(p)
        targets.append(tgt)
    if const_sum is not None:
        if not abs(const_sum - 1.0) <= PROB_TOLERANCE:
            raise _state_error(prog, cmd, packed, 0, f"the update probabilities sum to "
                                                     f"{const_sum!r}, not 1")
        return _Updates(probs, targets)
    _check_sum(prog, cmd, packed, total)
    return _Updates(probs, targets)


def _assign_masks(prog: _Program, cmd: _Cmd):
    """(keep, mine): per word, the bits of the variables ``cmd`` does not / does assign."""
    masks = prog.__dict__.setdefault("_assign_masks", {})
    if cmd.id not in masks:
        mine = np.zeros(prog.n_words, np.int64)
        for name in cmd.assigned:
            v = prog.var[name]
            mine[v.word] |= v.mask << v.shift
        masks[cmd.id] = (~mine, mine)
    return masks[cmd.id]


def _expand(lo, hi):
    """Index arrays pairing each j with the positions lo[j]:hi[j] (vectorised ranges)."""
    lens = hi - lo
    total = int(lens.sum())
    j = np.repeat(np.arange(lens.size), lens)
    pos = np.arange(total) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(lo, lens)
    return j, pos


def build_program(program: P.Program, constants: Mapping[str, object] | None = None, *,
                  fix_deadlocks: bool = True, valuations: bool = True,
                  info: BuildInfo | None = None, progress: bool | None = None
                  ) -> Model | IntervalModel:
    """Build the explicit model of a parsed PRISM program.  See :func:`mcadas.prism.build`."""
    from .parser import _no_gc
    with _no_gc():
        return _build_program(program, constants, fix_deadlocks=fix_deadlocks,
                              valuations=valuations, info=info, progress=progress)


def _build_program(program, constants, *, fix_deadlocks, valuations, info, progress):
    import time

    t0 = time.perf_counter()
    info = info if info is not None else BuildInfo()
    prog = _Program(program, constants)
    is_dtmc = program.model_type == "dtmc"
    W = prog.n_words
    tree = _index(prog.cmds)
    # choice groups: unlabelled commands first (by command id: module order, then command
    # order), then one group per action in order of first appearance
    n_cmds = len(prog.cmds)
    group_action = [c.action for c in prog.cmds] + [lab for lab, _ in prog.patterns] + [None]
    dead_group = len(group_action) - 1
    trew = _transition_rewards(prog, program.rewards)
    init = _initial_states(prog)
    init_keys = _keys(init)
    if np.unique(init_keys).size != init_keys.size and W == 1:  # pragma: no cover
        init = np.unique(init, axis=0)
        init_keys = _keys(init)
    known = _Known(prog.bits, W)
    known.add(init_keys, np.arange(init.shape[0], dtype=np.int64))
    states = _States(W)
    states.extend(init)
    n_states = init.shape[0]
    base = 0
    # per level: transitions per row (int32), targets (int32 ids), probabilities; for an
    # MDP also choices per state and each row's choice group
    counts_l, cols_l, probs_l = [], [], []
    choices_l, row_group_l = [], []
    row_rew_l = {i: [] for i in trew}
    dead_l = []
    bar = _Bar(progress)
    # a breadth-first level is explored in chunks of at most CHUNK states (the same state
    # order: new states are numbered by first occurrence, chunk after chunk), so the
    # per-level intermediates stay small however wide the level
    level, at, next_level = init, 0, []
    info.n_levels = 1
    # thin levels (a few states each) go through the compiled thin step, several levels at
    # a time (see _thin.py); the general step below remains the reference
    thin = compile_thin(prog, n_cmds, dead_group, fix_deadlocks) if THIN_MAX else None
    if thin is not None:
        # the thin step's cost grows with level size x atoms x global updates, the general
        # step's (with its command index) much less: thin only below that crossover
        thin.max_level = min(THIN_MAX, THIN_CELLS // max(
            1, (thin.na + thin.n_fn_atoms) * thin.n_global))
        if thin.max_level < 1:
            thin = None
    hist: list = []               # the last breadth-first levels (thin steps), for predict
    spec_budget, spec_wait, spec_backoff = SPEC_MIN, 0, 1
    while at < level.shape[0] or next_level:
        if at >= level.shape[0]:
            level, at, next_level = (next_level[0] if len(next_level) == 1 else np.concatenate(next_level)), 0, []
            info.n_levels += 1
        if thin is not None and at == 0 and level.shape[0] <= thin.max_level:
            if not hist or hist[-1] is not level:
                hist = [level]        # the levels explored the thin way just before this one
            step = None
            if spec_wait:
                spec_wait -= 1
            elif len(hist) >= 3:
                # levels that repeat with a shift: guess many of the next ones and check
                # them in one expansion (_spec_step)
                guess = predict(thin, hist, spec_budget)
                if guess is not None:
                    try:
                        got = _spec_step(thin, prog, level, *guess, base, n_states, known,
                                         is_dtmc, trew, group_action, dead_group)
                    except Fallback:
                        got = None    # _thin_step decides (a guessed state may be garbage)
                    if got is not None:
                        step, levels, J, K = got     # a valid step, however many were right
                    if got is None or J == 0:
                        spec_wait, spec_backoff = spec_backoff, min(2 * spec_backoff, 64)
                    else:
                        spec_budget = min(2 * spec_budget, SPEC_MAX) if J == K else SPEC_MIN
                        spec_backoff = 1
            if step is None:
                try:
                    step, levels = _thin_step(thin, prog, level, base, n_states, known,
                                              is_dtmc, trew, group_action, dead_group)
                except Fallback:
                    thin = None   # the general step takes over from this level (and reports)
            if step is not None:
                hist += levels
                if len(hist) > 2 * SPEC_PERIOD + 1:
                    del hist[:len(hist) - 2 * SPEC_PERIOD - 1]
                (n_rows, counts, col_ids, prob_t, n_choice, r_grp, rew_t, dead_ids, n_over,
                 new_keys, new_ids, new_rows, nxt, n_new_levels) = step
                counts_l.append(counts)
                cols_l.append(col_ids)
                probs_l.append(prob_t)
                if not is_dtmc:
                    choices_l.append(n_choice)
                    row_group_l.append(r_grp)
                for i, r in rew_t.items():
                    row_rew_l[i].append(r)
                if dead_ids is not None:
                    dead_l.append(dead_ids)
                info.n_overlapping += n_over
                if new_ids.size:
                    known.add(new_keys, new_ids)
                    states.extend(new_rows)
                n_states += new_ids.size
                base += n_rows
                info.n_levels += n_new_levels
                level, at = nxt, 0
                bar.update(base, n_states)
                continue
        frontier = level[at:at + CHUNK]
        at += frontier.shape[0]
        m = frontier.shape[0]
        cols = _Cols(frontier, prog.var)
        enabled: dict[int, np.ndarray] = {}
        _enabled(tree, np.arange(m, dtype=np.int64), cols, enabled, prog.var)
        ups = {cid: _evaluate_updates(prog, prog.cmds[cid], frontier[idx])
               for cid, idx in enabled.items()}
        E_src, E_tgt, E_p, E_g, E_c, E_u = [], [], [], [], [], []
        # unlabelled commands: one choice each
        for c in prog.unlabelled:
            idx = enabled.get(c.id)
            if idx is None:
                continue
            g = c.id
            for u, (p, t) in enumerate(zip(ups[c.id].probs, ups[c.id].targets)):
                E_src.append(idx)
                E_tgt.append(t)
                E_p.append(p)
                E_g.append(np.full(idx.size, g, np.int32))
                E_c.append(np.zeros(idx.size, np.int64))
                E_u.append(np.full(idx.size, u, np.int64))
        # synchronised actions: the product over the modules of their enabled commands
        for ai, (_, per) in enumerate(prog.patterns):
            if any(not any(c.id in enabled for c in lst) for lst in per):
                continue
            part = None
            for lst in per:
                new = []
                for ci, c in enumerate(lst):
                    idx = enabled.get(c.id)
                    if idx is None:
                        continue
                    U = ups[c.id]
                    if part is None:
                        for u, (p, t) in enumerate(zip(U.probs, U.targets)):
                            new.append((idx, t, p, np.full(idx.size, ci, np.int64),
                                        np.full(idx.size, u, np.int64),
                                        np.full(idx.size, c.id, np.int32)))
                        continue
                    psrc, ptgt, pp, pc, pu, pf = part
                    lo = np.searchsorted(psrc, idx, "left")
                    hi = np.searchsorted(psrc, idx, "right")
                    j, pos = _expand(lo, hi)
                    if pos.size == 0:
                        continue
                    keep, mine_m = _assign_masks(prog, c)
                    mult = max(len(x.updates) for x in lst)
                    for u, (p, t) in enumerate(zip(U.probs, U.targets)):
                        # this command's variables from its own update, the rest as before
                        tg = (ptgt[pos] & keep) | (t[j] & mine_m)
                        new.append((psrc[pos], tg, pp[pos] * p[j],
                                    pc[pos] * len(lst) + ci, pu[pos] * mult + u, pf[pos]))
                if not new:
                    part = None
                    break
                if len(new) == 1 and (new[0][0].size < 2
                                      or bool((new[0][0][1:] > new[0][0][:-1]).all())):
                    # one piece, one row per state (a thin level's usual case): the sort
                    # below is the identity and the dense ranks are 0, 1, ...
                    src, tgt, pr, _, _, fid = new[0]
                    rank = np.arange(src.size, dtype=np.int64)
                    part = (src, tgt, pr, rank, rank.copy(), fid)
                    continue
                src = np.concatenate([x[0] for x in new])
                tgt = np.concatenate([x[1] for x in new])
                pr = np.concatenate([x[2] for x in new])
                ck = np.concatenate([x[3] for x in new])
                uk = np.concatenate([x[4] for x in new])
                fid = np.concatenate([x[5] for x in new])
                order = np.lexsort((uk, ck, src))
                src, tgt, pr, ck, uk, fid = (src[order], tgt[order], pr[order], ck[order],
                                             uk[order], fid[order])
                # dense re-ranking keeps the keys small however many modules take part
                ck = _dense(src, ck)
                uk = np.arange(src.size, dtype=np.int64)
                part = (src, tgt, pr, ck, uk, fid)
            if part is None:
                continue
            src, tgt, pr, ck, uk, fid = part
            E_src.append(src)
            E_tgt.append(tgt)
            E_p.append(pr)
            E_g.append(np.full(src.size, n_cmds + ai, np.int32))
            E_c.append(ck)
            E_u.append(uk)
        if E_src:
            src = np.concatenate(E_src)
            tgt = np.concatenate(E_tgt)
            prob = np.concatenate(E_p)
            grp = np.concatenate(E_g)
            ck = np.concatenate(E_c)
            uk = np.concatenate(E_u)
        else:
            src = np.zeros(0, np.int64)
            tgt = np.zeros((0, W), np.int64)
            prob = np.zeros((0, 2)) if prog.interval else np.zeros(0)
            grp = np.zeros(0, np.int32)
            ck = uk = np.zeros(0, np.int64)
        has = np.zeros(m, bool)
        has[src] = True
        dead = np.flatnonzero(~has)
        if dead.size:
            if not fix_deadlocks:
                k = int(dead[0])
                raise PrismError(f"{prog.source}: state ({_valuation_text(prog, frontier, k)}) "
                                 f"has no enabled command (deadlock); {int(dead.size)} such "
                                 f"states in this level (build with fix_deadlocks=True to add "
                                 f"self-loops)")
            dead_l.append(dead + base)
            src = np.concatenate([src, dead])
            tgt = np.concatenate([tgt, frontier[dead]])
            prob = np.concatenate([prob, np.ones((dead.size, 2) if prog.interval
                                                 else dead.size)])
            grp = np.concatenate([grp, np.full(dead.size, dead_group, np.int32)])
            ck = np.concatenate([ck, np.zeros(dead.size, np.int64)])
            uk = np.concatenate([uk, np.zeros(dead.size, np.int64)])
        keep = (prob[:, 1] != 0) if prog.interval else (prob != 0)
        if not keep.all():
            src, tgt, prob, grp, ck, uk = (src[keep], tgt[keep], prob[keep], grp[keep],
                                           ck[keep], uk[keep])
        order = np.lexsort((uk, ck, grp, src))
        src, tgt, prob, grp, ck = src[order], tgt[order], prob[order], grp[order], ck[order]
        change = np.ones(src.size, bool)
        if src.size > 1:
            change[1:] = (src[1:] != src[:-1]) | (grp[1:] != grp[:-1]) | (ck[1:] != ck[:-1])
        starts = np.flatnonzero(change)
        r_src, r_grp = src[starts], grp[starts]
        n_choice = np.bincount(r_src, minlength=m)
        if is_dtmc:
            over = n_choice > 1
            if over.any():
                info.n_overlapping += int(over.sum())
                prob = prob / (n_choice[src][:, None] if prog.interval else n_choice[src])
        # successors: ids of known states, new ones numbered by first occurrence
        keys = _keys(tgt)
        uniq, first, inv = np.unique(keys, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        if W > 1 and not (tgt[first[inv]] == tgt).all():  # pragma: no cover - 2^-64 odds
            raise PrismError(f"{prog.source}: state hash collision; please report")
        ids = known.lookup(uniq)
        if W > 1:
            hit = ids >= 0
            if hit.any() and not (states.data[ids[hit]] == tgt[first[hit]]).all():
                raise PrismError(f"{prog.source}: state hash collision; please report")  # pragma: no cover
        new = np.flatnonzero(ids < 0)
        if new.size:
            new = new[np.argsort(first[new], kind="stable")]
            ids[new] = n_states + np.arange(new.size)
            known.add(uniq[new], ids[new])
            n_states += new.size
        tgt_id = ids[inv]
        # rows
        if is_dtmc:
            counts_l.append(np.bincount(src, minlength=m).astype(np.int32))
        else:
            counts_l.append(np.diff(np.append(starts, src.size)).astype(np.int32))
            choices_l.append(n_choice.astype(np.int32))
            row_group_l.append(r_grp)
        for i, by_act in trew.items():
            r = _choice_rewards(by_act, r_grp, r_src, frontier, prog.var, group_action,
                                dead_group)
            if is_dtmc:
                row_rew_l[i].append(np.bincount(r_src, weights=r / n_choice[r_src],
                                                minlength=m))
            else:
                row_rew_l[i].append(r)
        cols_l.append(tgt_id.astype(np.int32) if n_states < _INT32 else tgt_id)
        probs_l.append(prob)
        base += m
        if new.size:
            nxt = tgt[first[new]]
            states.extend(nxt)
            next_level.append(nxt)
        # peak memory: this chunk's intermediates go before the next chunk's are made
        del src, tgt, tgt_id, prob, keys, inv, ids, uniq, first, cols, enabled, ups, frontier
        bar.update(base, n_states)
    bar.close()
    del known                     # the lookup structure is not needed any more
    release_free_heap()           # the exploration's freed scratch arrays, before the model
    packed = states.rows()
    del states
    n = packed.shape[0]
    cols_all = _Cols(packed, prog.var)
    labels = {}
    for name, expr in program.labels.items():
        e = prog.comp.compile(expr)
        if e.kind != "bool":
            raise prog.comp.error(expr, f'label "{name}" is not a boolean expression')
        labels[name] = _full(e.fn(cols_all), n, bool)
    dead_mask = np.zeros(n, bool)
    if dead_l:
        dead_mask[np.concatenate(dead_l)] = True
    labels["deadlock"] = dead_mask
    info.n_deadlocks = int(dead_mask.sum())
    for name, expr in program.formulas.items():
        if name in labels or name in prog.var:
            continue
        e = prog.comp.compile(expr)
        if e.kind == "bool":
            labels[name] = _full(e.fn(cols_all), n, bool)
    rew_models = {}
    for i, rs in enumerate(program.rewards):
        name = rs.name if rs.name is not None else ("" if "" not in rew_models else str(i + 1))
        state = None
        items = [it for it in rs.items if not it.transition]
        if items:
            state = np.zeros(n)
            for it in items:
                g = prog.comp.compile(it.guard, it.pos)
                v = prog.comp.compile(it.value, it.pos)
                if g.kind != "bool" or v.kind == "bool":
                    raise prog.comp.error(it.guard, "a reward item needs a boolean guard and "
                                                    "a numeric value", it.pos)
                state += np.where(_full(g.fn(cols_all), n, bool),
                                  _full(v.fn(cols_all), n, float), 0.0)
        action = None
        if i in trew:
            action = np.concatenate(row_rew_l[i]) if row_rew_l[i] else np.zeros(0)
        rew_models[name] = RewardModel(state=state, action=action)
    del cols_all                  # its decoded int64 columns
    # the matrices: each per-level list is copied into one preallocated array and dropped
    # on the way, so the peak is the final arrays plus one level
    n_id = min(_INT32, n_states)
    col = _join(cols_l, np.int32 if n_id < _INT32 else np.int64)
    prob = _join(probs_l, np.float64)
    counts = _join(counts_l, np.int32)
    vals = None
    if valuations:
        vals = Valuations(tuple(v.name for v in prog.vars), _columns(packed, prog.vars))
    del packed                    # the states' rows: decoded into labels, rewards, valuations
    if info.n_overlapping:
        msg = (f"{prog.source}: {info.n_overlapping} states have several enabled commands; "
               f"as in PRISM, they are chosen uniformly at random")
        info.warnings.append(msg)
        warnings.warn(msg, PrismWarning, stacklevel=3)
    if info.n_deadlocks:
        msg = (f"{prog.source}: {info.n_deadlocks} deadlock states got a self-loop (label "
               f'"deadlock")')
        info.warnings.append(msg)
        warnings.warn(msg, PrismWarning, stacklevel=3)
    init_ids = np.arange(init.shape[0])
    if not is_dtmc:
        gs = np.zeros(n + 1, np.int64)
        np.cumsum(_join(choices_l, np.int64), out=gs[1:])
        groups = _join(row_group_l, np.int32)
        has_act = any(a is not None for a in group_action)
        acts = np.array(group_action, dtype=object)[groups] if has_act else None
        del groups
    if prog.interval:
        from ..models.interval import IntervalDtmc, IntervalMdp
        if is_dtmc:
            # the bounds' matrices own their arrays (each is sorted in place)
            model = IntervalDtmc(_csr(counts, col.copy(), prob[:, 0].copy(), n),
                                 _csr(counts, col, prob[:, 1].copy(), n),
                                 initial_states=init_ids, labels=labels, rewards=rew_models,
                                 valuations=vals)
        else:
            model = IntervalMdp(_csr(counts, col.copy(), prob[:, 0].copy(), n),
                                _csr(counts, col, prob[:, 1].copy(), n),
                                group_starts=gs, initial_states=init_ids, labels=labels,
                                rewards=rew_models, valuations=vals, action_labels=acts)
    else:
        mat = _csr(counts, col, prob, n)
        del counts, col, prob     # (the matrix holds col and prob)
        if is_dtmc:
            model = Dtmc(mat, initial_states=init_ids, labels=labels, rewards=rew_models,
                         valuations=vals)
        else:
            model = Mdp(mat, group_starts=gs, initial_states=init_ids, labels=labels,
                        rewards=rew_models, valuations=vals, action_labels=acts)
        del mat
    info.seconds = time.perf_counter() - t0
    model.__dict__["_prism"] = {"constants": dict(prog.constants),
                                "formulas": dict(program.formulas), "info": info}
    return model


def _thin_step(thin: ThinPlan, prog: _Program, level: np.ndarray, base: int, n_states: int,
               known: _Known, is_dtmc: bool, trew: dict, group_action: list, dead_group: int):
    """Explore a thin level and the next ones (up to THIN_DEPTH levels and THIN_BUDGET
    expanded states, while each has at most THIN_MAX states) without looking states up,
    then number the new ones once.  The states numbered base.. are ``level`` (all states
    before it are explored, so n_states == base + len(level)).

    A state of a level is expanded unless it occurred before in the level or is in the
    plan's table of keys seen (checked every THIN_EVERY levels): a repeated state repeats a
    subtree that holds no first occurrence.  Returns the rows of the explored states (the
    level and the new states of the inner levels) and the new states, exactly as the
    general step would produce them level by level; changes nothing but the table
    (Fallback: the general step must do this level)."""
    m0 = level.shape[0]
    X = thin.decode(level)
    thin.remember(thin.keys(X))
    par, ups, ks, ps, xs, sizes = [], [], [], [], [], []
    off, m, total, depth = 0, m0, 0, 0
    eidx = None               # the previous level's nodes that were expanded (None: all)
    max_level = thin.max_level
    while True:
        ts, tu, Xc, p = thin.expand(X)
        if eidx is not None:
            ts = eidx.take(ts)
        par.append(ts + off if off else ts)
        ups.append(tu)
        ps.append(p)
        if not thin.range_safe:
            xs.append(Xc)
        k = thin.keys(Xc)
        ks.append(k)
        off += m
        m = k.size
        sizes.append(m)
        total += m
        depth += 1
        if depth >= THIN_DEPTH or m > max_level or total > THIN_BUDGET or m == 0:
            break
        # expand each state once: a state seen before (in the table of keys seen)
        # repeats a subtree without first occurrences (a repeat kept for a level costs
        # rows, not calls)
        if depth % THIN_EVERY:
            eidx = None
            X = Xc
            continue
        eidx = thin.fresh(k)
        if eidx.size == m:
            eidx = None
            X = Xc
        elif eidx.size == 0:
            break
        else:
            X = Xc.take(eidx, axis=0)
    if not thin.range_safe:
        thin.check(xs[0] if depth == 1 else np.concatenate(xs))
    if depth == 1:
        TP, TU, keys, PR = par[0], ups[0], ks[0], ps[0]
    else:
        TP, TU, keys, PR = (np.concatenate(par), np.concatenate(ups), np.concatenate(ks),
                            np.concatenate(ps))
    if keys.dtype != np.int64:
        keys = keys.astype(np.int64)
    T = TP.size
    uniq, first, inv = np.unique(keys, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    ids = known.lookup(uniq)
    new = np.flatnonzero(ids < 0)
    if new.size:
        new = new[np.argsort(first[new], kind="stable")]
        ids[new] = n_states + np.arange(new.size)
    node_id = ids[inv]
    fn = first[new]                       # the new states' first occurrences, in id order
    last = T - m                          # the last level's first node
    n_inner = int(np.searchsorted(fn, last))
    real = np.zeros(m0 + T, bool)         # explored here: the level and the inner new ones
    real[:m0] = True
    real[m0 + fn[:n_inner]] = True
    sel = real[TP]
    R = m0 + n_inner
    rank = np.cumsum(real) - 1
    rsrc = rank[TP[sel]]
    tgt = node_id[sel]
    rows = _thin_rows(thin, prog, R, rsrc, tgt, TU[sel], PR[sel], base, n_states + new.size,
                      is_dtmc, trew,
                      group_action, dead_group,
                      lambda: np.concatenate([level, keys[:, None]])[np.flatnonzero(real)])
    new_rows = keys[fn][:, None]
    nxt = new_rows[n_inner:]
    # the breadth-first levels of the new states (each a level of the general step)
    level_starts = np.cumsum([0] + sizes)
    per = np.bincount(np.searchsorted(level_starts, fn, "right"), minlength=depth + 1)[1:]
    n_new_levels = int(np.count_nonzero(per))
    ends = np.cumsum(per)
    lo = max(0, depth - 2 * SPEC_PERIOD - 1)      # predict looks at the last levels only
    levels = [new_rows[(ends[i - 1] if i else 0):ends[i]] for i in range(lo, depth - 1)]
    levels.append(nxt)
    return (*rows, uniq[new], ids[new], new_rows, nxt, n_new_levels), levels


def _thin_rows(thin, prog, R, rsrc, tgt, tu, prob, base, n_id, is_dtmc, trew, group_action,
               dead_group, explored):
    """The rows of R explored states (ids base..) from their transitions in order (source
    rank, target id, global update, probability), as the general step makes them: deadlock
    self-loops, choices, overlapping DTMC commands, rewards (``explored()``: the states'
    packed rows; ``n_id``: the states numbered after them).  Returns (R, counts, targets, probabilities, choices per state, choice
    groups, rewards, deadlock ids, overlapping states)."""
    if not thin.may_zero:
        # deadlocks: explored states without a transition (a self-loop each)
        dead = np.flatnonzero(np.bincount(rsrc, minlength=R) == 0)
        if dead.size:
            if not thin.fix_deadlocks:
                raise Fallback
            order = np.argsort(np.concatenate([rsrc, dead]), kind="stable")
            rsrc = np.concatenate([rsrc, dead])[order]
            tgt = np.concatenate([tgt, base + dead])[order]
            tu = np.concatenate([tu, np.full(dead.size, thin.n_global)])[order]
            prob = np.concatenate([prob, np.ones(dead.size)])[order]
    g = thin.gcmd[tu]
    change = np.ones(rsrc.size, bool)
    if rsrc.size > 1:
        change[1:] = (rsrc[1:] != rsrc[:-1]) | (g[1:] != g[:-1])
    starts = np.flatnonzero(change)
    r_src = rsrc[starts]
    n_choice = np.bincount(r_src, minlength=R)
    n_over = 0
    if is_dtmc:
        over = n_choice > 1
        if over.any():
            n_over = int(over.sum())
            prob = prob / n_choice[rsrc]
        counts = np.bincount(rsrc, minlength=R).astype(np.int32)
    else:
        counts = np.diff(np.append(starts, rsrc.size)).astype(np.int32)
    r_grp = thin.group[tu[starts]]
    dead = tu == thin.n_global
    dead_ids = base + rsrc[dead] if dead.any() else None
    rew_t = {}
    if trew:
        rows = explored()
        for i, by_act in trew.items():
            r = _choice_rewards(by_act, r_grp, r_src, rows, prog.var, group_action,
                                dead_group)
            rew_t[i] = np.bincount(r_src, weights=r / n_choice[r_src], minlength=R) \
                if is_dtmc else r
    col_ids = tgt.astype(np.int32) if n_id < _INT32 else tgt
    return (R, counts, col_ids, prob, n_choice.astype(np.int32), r_grp, rew_t, dead_ids,
            n_over)


def _spec_step(thin: ThinPlan, prog: _Program, level: np.ndarray, XA: np.ndarray,
               keyA: np.ndarray, d: np.ndarray, K: int, psizes: list, base: int,
               n_states: int, known: _Known, is_dtmc: bool, trew: dict, group_action: list,
               dead_group: int):
    """Explore ``level`` and the guessed next levels (_thin.predict: the last P levels
    ``XA`` shifted by ``j d``, j = 1..K; ``level`` is XA's last) in one expansion of
    ``XA`` (ThinPlan.shifted), and keep the longest prefix of the guess that is what
    breadth-first exploration finds.  Guessed level j+1 is right (given levels 1..j are)
    when every successor of level j not known before is in a guessed level <= j+1 and the
    states of guessed level j+1 occur first among level j's successors, in their order:
    they are then exactly the first occurrences of level j's new successors.  The
    explored states are ``level`` and the right guessed levels 1..J; the new successors
    of level J (first occurrences, in order) form the next level.  Returns (the
    _thin_step tuple, the levels found, J, the guessed levels) or None when no guessed
    level is usable.  Fallback: the thin step must do this level."""
    m0, a, P = level.shape[0], XA.shape[0], len(psizes)
    got = thin.shifted(XA, d, K)
    if got is None:
        return None
    tsA, tuA, kA, dkA, pA, K = got
    j = np.arange(1, K + 1, dtype=np.int64)
    # the guessed states (level-major), their levels 1..K P
    gk = (keyA[None, :] + (j * thin.key_shift(d))[:, None]).ravel()
    alev = np.repeat(np.arange(1, P + 1, dtype=np.int64), psizes)
    glev = (((j - 1) * P)[:, None] + alev[None, :]).ravel()
    ng = gk.size
    gstart = np.zeros(K * P + 1, np.int64)
    np.cumsum(np.tile(psizes, K), out=gstart[1:])
    # they must be new and distinct: the guess ends before the first level that is not
    order = np.argsort(gk, kind="stable")
    sk = gk[order]
    bad = np.empty(gk.size, bool)
    bad[order] = known.lookup(sk) >= 0         # (sorted queries: cache-friendly searches)
    bad[order[1:][sk[1:] == sk[:-1]]] = True
    if bad.any():
        K = int(glev[int(np.argmax(bad))]) - 1      # now a number of levels, not periods
        if K < 1:
            return None
        ng = int(gstart[K])
        gk, glev, gstart = gk[:ng], glev[:ng], gstart[:K + 1]
        order = np.argsort(gk, kind="stable")
        sk = gk[order]
    else:
        K = K * P
    # the transitions: level's (XA's last m0 rows), then each guessed period's (XA's,
    # shifted), cut to the guessed levels
    c0 = int(np.searchsorted(tsA, a - m0))
    nper = -(-K // P)                              # periods touched
    jj = j[:nper]
    ts = np.concatenate([tsA[c0:] - (a - m0),
                         (m0 + (jj - 1) * a)[:, None] + tsA[None, :]], axis=None)
    tu = np.concatenate([tuA[c0:], np.tile(tuA, nper)])
    pr = np.concatenate([pA[c0:], np.tile(pA, nper)])
    k = np.concatenate([kA[c0:], kA[None, :] + jj[:, None] * dkA[None, :]], axis=None)
    plev = np.concatenate([np.zeros(tsA.size - c0, np.int64),
                           (((jj - 1) * P)[:, None] + alev[tsA][None, :]).ravel()])
    T = int(np.searchsorted(plev, K, "right"))
    ts, tu, pr, k, plev = ts[:T], tu[:T], pr[:T], k[:T], plev[:T]
    pos = np.searchsorted(sk, k)
    pos[pos == ng] = 0
    hit = sk[pos] == k
    g = order[pos]                                 # the guessed state of a hit
    tl = np.where(hit, glev[g], K + 2)
    kid = np.full(T, -1, np.int64)
    miss = np.flatnonzero(~hit)
    if miss.size:
        mo = np.argsort(k[miss])
        kid[miss[mo]] = known.lookup(k[miss[mo]])
    fresh = kid < 0
    # level j + 1 is wrong where a new successor of level j is not guessed at <= j + 1 ...
    J = K
    wrong = np.flatnonzero(fresh & (tl > plev + 1))
    if wrong.size:
        J = min(J, int(plev[wrong[0]]))
    # ... or a guessed state of level j + 1 does not occur first among level j's
    # successors, in order
    hi = np.flatnonzero(hit)
    ug, fi = np.unique(g[hi], return_index=True)
    first = np.full(ng, T, np.int64)
    first[ug] = hi[fi]
    ok = first < T
    ok[ok] = plev[first[ok]] == glev[ok] - 1
    inc = np.ones(ng, bool)
    inc[1:] = first[1:] > first[:-1]
    inc[gstart[:-1]] = True                        # order is checked within a level
    ok &= inc
    if not ok.all():
        J = min(J, int(glev[int(np.argmin(ok))]) - 1)
    ta = int(np.searchsorted(plev, J, "right"))    # the transitions of levels 0..J
    nj = int(gstart[J])
    R = m0 + nj
    ids = kid[:ta]
    acc = hit[:ta] & (tl[:ta] <= J)
    ids[acc] = n_states + g[:ta][acc]
    rest = np.flatnonzero(ids < 0)                 # new successors of level J: next level
    uniq, fo, inv = np.unique(k[rest], return_index=True, return_inverse=True)
    o = np.argsort(fo, kind="stable")
    rank = np.empty(o.size, np.int64)
    rank[o] = np.arange(o.size)
    ids[rest] = n_states + nj + rank[inv.reshape(-1)]
    nxt_keys = uniq[o]
    rows = _thin_rows(thin, prog, R, ts[:ta], ids, tu[:ta], pr[:ta], base,
                      n_states + nj + nxt_keys.size, is_dtmc, trew, group_action, dead_group,
                      lambda: np.concatenate([level, gk[:nj, None]]))
    new_keys = np.concatenate([gk[:nj], nxt_keys])
    new_rows = new_keys[:, None]
    nxt = new_rows[nj:]
    lo = max(0, J - 2 * SPEC_PERIOD)
    levels = [new_rows[gstart[i]:gstart[i + 1]] for i in range(lo, J)] + [nxt]
    n_new_levels = J + (1 if nxt_keys.size else 0)
    step = (*rows, new_keys, n_states + np.arange(new_keys.size), new_rows, nxt,
            n_new_levels)
    return step, levels, J, K


def _dense(src, key):
    """Dense rank of (src, key) pairs in sorted order (keys restart per src)."""
    change = np.ones(src.size, bool)
    if src.size > 1:
        change[1:] = (src[1:] != src[:-1]) | (key[1:] != key[:-1])
    return np.cumsum(change) - 1


_INT32 = 2**31 - 1


def _join(parts: list, dtype) -> np.ndarray:
    """``np.concatenate(parts)`` into one preallocated array, emptying ``parts`` on the way
    (each piece is freed once copied)."""
    total = sum(len(p) for p in parts)
    out = np.empty((total,) + (parts[0].shape[1:] if parts else ()), dtype)
    parts.reverse()
    k = 0
    while parts:
        p = parts.pop()
        out[k:k + len(p)] = p
        k += len(p)
    return out


def _column_type(v: _Var):
    """The narrowest type of a variable's values."""
    if v.kind == "bool":
        return np.bool_
    for t in (np.int8, np.int16, np.int32, np.int64):
        if np.iinfo(t).min <= v.low and max(v.high, v.high - v.low) <= np.iinfo(t).max:
            return t
    return np.int64


def _columns(packed: np.ndarray, variables) -> dict:
    """Every variable's values for all states, each in the narrowest type of its range,
    decoded in row blocks (a block of packed rows stays in cache for all variables)."""
    n = packed.shape[0]
    out = {v.name: np.empty(n, _column_type(v)) for v in variables}
    raw = np.empty(min(n, _DECODE_BLOCK), np.int64)
    for lo in range(0, n, _DECODE_BLOCK):
        hi = min(n, lo + _DECODE_BLOCK)
        r = raw[:hi - lo]
        for v in variables:
            np.right_shift(packed[lo:hi, v.word], v.shift, out=r)
            r &= v.mask
            col = out[v.name][lo:hi]
            col[...] = r                      # (bool: nonzero; ints: exact, the offset next)
            if v.kind != "bool" and v.low:
                col += col.dtype.type(v.low)
    return out


_DECODE_BLOCK = 1 << 16


def _csr(counts, col, prob, ncols):
    """The CSR matrix of rows given in order: ``counts`` entries per row; the builder owns
    the arrays, so the model takes them without a copy."""
    nrows = counts.size
    idx_dtype = np.int32 if ncols < _INT32 and len(col) < _INT32 else np.int64
    indptr = np.zeros(nrows + 1, idx_dtype)
    np.cumsum(counts, dtype=idx_dtype, out=indptr[1:])
    m = sp.csr_matrix((prob, col.astype(idx_dtype, copy=False), indptr),
                      shape=(nrows, ncols))
    m._mcadas_owned = True
    return m


def _full(v, n, dtype):
    v = np.asarray(v)
    if v.ndim == 0:
        return np.full(n, v.item(), dtype=dtype)
    return v.astype(dtype, copy=False)


def _transition_rewards(prog: _Program, rewards):
    """{structure index: {action or None: [(guard, value)]}} for structures with [a] items."""
    out = {}
    for i, rs in enumerate(rewards):
        items = [it for it in rs.items if it.transition]
        if not items:
            continue
        by_act: dict = {}
        for it in items:
            g = prog.comp.compile(it.guard, it.pos)
            v = prog.comp.compile(it.value, it.pos)
            if g.kind != "bool" or v.kind == "bool":
                raise prog.comp.error(it.guard, "a reward item needs a boolean guard and a "
                                                "numeric value", it.pos)
            by_act.setdefault(it.action, []).append((g, v))
        out[i] = by_act
    return out


def _reward_value(items, sub, size):
    total = np.zeros(size)
    for g, v in items:
        total += np.where(np.broadcast_to(g.fn(sub), (size,)),
                          np.broadcast_to(v.fn(sub), (size,)), 0.0)
    return total


def _valuation_text(prog: _Program, packed: np.ndarray, k: int) -> str:
    cols = _Cols(packed[k:k + 1], prog.var)
    parts = []
    for v in prog.vars:
        x = cols[v.name][0]
        parts.append(f"{v.name}={str(bool(x)).lower() if v.kind == 'bool' else int(x)}")
    return ", ".join(parts)


def _state_error(prog, cmd: _Cmd, packed: np.ndarray, k: int, what: str) -> PrismError:
    c = cmd.source
    where = f"{prog.source}:{c.pos.line}:{c.pos.column}" if c.pos else prog.source
    text = str(c)
    if len(text) > 120:
        text = text[:117] + "..."
    return PrismError(f"{where}: in state ({_valuation_text(prog, packed, k)}), command "
                      f"'{text}' of module {cmd.module_name}: {what}")


class _Bar:
    """Progress on stderr for long builds (states explored / found, rate)."""

    def __init__(self, enabled):
        import sys
        import time
        self.stream = sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else bool(enabled)
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.shown = False

    def update(self, explored, discovered):
        if not self.enabled:
            return
        import time
        now = time.perf_counter()
        if now - self.last < 0.5:
            return
        self.last = now
        self.shown = True
        rate = explored / max(now - self.t0, 1e-9)
        self.stream.write(f"\rbuilding: {explored:,} states explored, {discovered:,} found "
                          f"({rate:,.0f} states/s)")
        self.stream.flush()

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()

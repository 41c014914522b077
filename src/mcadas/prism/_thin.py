"""The builder's path for thin breadth-first levels (a few states per level, thousands of
levels, as in brp or firewire_dl).

The general exploration step (builder.py) costs a few hundred numpy calls per level, whatever
the level's size: a command's guard, its updates, the synchronised products, the duplicates
and the row bookkeeping each take their calls.  On a model of 166,000 states in 12,000 levels
that fixed cost is the whole build time.  This module compiles the program once into a few
matrices, so that one level costs about fifteen numpy calls on tiny arrays, independent of
the number of commands:

* A state is a row of ``X = [x_1 .. x_n, 1]`` (float64; variable values, exact below 2^50).
* Guard conjuncts that are linear comparisons of integers (``s=2``, ``nrtr<MAX``,
  ``!(r_ab=br)``, ``b``) become *atoms* ``a.x + c <= 0``: ``x = 0`` is the pair
  ``x <= 0``, ``-x <= 0``; ``x != 0`` the exclusive pair ``x + 1 <= 0``, ``-x + 1 <= 0``;
  ``!(x <= 0)`` is ``-x + 1 <= 0``.  One product ``V = X @ M`` gives every atom's value,
  ``X`` itself and the linear update values (``i+1``, ``!s_ab``, constants); other guard
  conjuncts and update values (``min(x+1,K)``) are evaluated by their compiled closures.
* The system's commands are flattened at compile time into *global updates*: each
  unlabelled command's updates, and for each synchronised action each combination of one
  command per module and one update per command (first module varying slowest, as the
  general step orders them).  A global update is enabled where its literals hold:
  ``(V <= 0) @ G == k`` (``G`` counts each literal's atoms, -1 for a negated closure).  A
  boolean assigned a literal (``fs'=(i=1)``) splits its update into exclusive variants.
* The successor of a state under a global update is one gather from ``V``: ``SRC`` names,
  for each variable, the column its new value comes from (the variable itself when not
  assigned).  Probabilities are a table (constant ones) or a product of columns
  (state-dependent ones), multiplied in the general step's order (bit-identical values).

On top of that the builder explores several levels per step (``builder._thin_step``): it
expands a thin level up to THIN_DEPTH levels deep *without* looking states up, then numbers
the new states once.  The first occurrence (in level-major, then expansion order) of a state
not known before is exactly the state breadth-first exploration finds, in the same order, and
every node on the path to a first occurrence is itself a first occurrence, so the state
numbering, rows and labels are those of the general step, level by level.  Nodes already
seen (a direct-mapped table of keys seen, checked every THIN_EVERY levels) are not expanded
again: they repeat subtrees without first occurrences.  The general step remains the
reference: an anomaly -- a value out of range, a probability problem, a deadlock that must
be an error -- makes the builder redo the level the general way, which reports it.

Levels that repeat with a shift (brp: every 12 levels the same states, ``i`` up by 2) are
guessed instead (:func:`predict`): the builder expands the last period once for all the
guessed periods (:meth:`ThinPlan.shifted`, linear programs only) and keeps the longest
prefix of the guess that breadth-first exploration finds (``builder._spec_step``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..pctl import ast as A

#: a level is expanded the thin way while it has at most this many states, and at most
#: THIN_CELLS / (atoms x global updates) (the size of the guard product)
THIN_MAX = 1024
THIN_CELLS = 1 << 21
#: at most this many levels per step, and at most this many expanded states per step
THIN_DEPTH = 64
THIN_BUDGET = 8192
#: levels are cut down to their fresh states every THIN_EVERY levels
THIN_EVERY = 2
#: speculation on levels that repeat with a shift (see predict): periods of up to
#: SPEC_PERIOD levels; between SPEC_MIN and SPEC_MAX guessed states per step
SPEC_PERIOD = 32
SPEC_MIN = 2048
SPEC_MAX = 1 << 16
#: compile-time limits (beyond them the general step is used throughout)
MAX_GLOBAL = 4096            # global updates
MAX_CELLS = 400_000          # atoms x global updates (the guard matrix)
MAX_CLOSURES = 24            # expressions evaluated by closures per level
_EXACT = float(2 ** 50)      # |values| and linear combinations stay exact in float64

_CMP_OPS = ("=", "!=", "<", "<=", ">", ">=")


class Fallback(Exception):
    """The thin step cannot decide this level: let the general step do it."""


class _XCols(dict):
    """The typed variable columns of a thin level's ``X``, for compiled closures."""

    def __init__(self, X: np.ndarray, index: dict, isbool: dict):
        super().__init__()
        self.X = X
        self.index = index
        self.isbool = isbool

    def __missing__(self, name):
        col = self.X[:, self.index[name]]
        col = col.astype(bool) if self.isbool[name] else col.astype(np.int64)
        self[name] = col
        return col


@dataclass
class _Lin:
    """A linear integer expression ``sum coef[v] * v + const``."""

    coef: dict
    const: int

    def key(self):
        return tuple(sorted((k, v) for k, v in self.coef.items() if v)), self.const


class ThinPlan:
    """A program compiled for thin levels (see the module docstring); ``None`` from
    :func:`compile_thin` when the program is outside what it handles."""

    nv: int                  # variables; X = [x_1 .. x_nv, 1] has n1 = nv + 1 columns
    n1: int
    na: int                  # linear atoms "value <= 0": the first na columns of X @ M
    M: Any                   # (n1, na + n1 + nc): atoms, X itself, linear update values
    fn_atoms: list           # closures of the other guard conjuncts
    n_fn_atoms: int
    G: Any                   # (columns of X @ M + fn atoms, n_global): literal coefficients
    kk: Any                  # (n_global,): a global update is enabled where T @ G == kk
    fn_vals: list            # closures of the other update values
    width: int               # columns of the sources [X @ M, closure values]
    n_global: int            # global updates; index n_global is the deadlock self-loop
    SRC: Any                 # (n_global + 1, n1): the source column of each new value
    P: Any                   # (n_global + 1,): constant probabilities
    fn_probs: list           # closures of state-dependent probabilities
    consts: Any              # constant probability factors (when some are state-dependent)
    FCOL: Any                # (n_global + 1, r): factor columns of [consts, fn_probs]
    sums: list               # (command, its probabilities' columns) where state-dependent
    BCOL: Any                # (n_global + 1, r): the commands' "sum is not 1" flags
    poison: Any              # (n_global + 1,) bool: invalid constant probabilities, or None
    group: Any               # (n_global + 1,) the builder's choice group
    gcmd: Any                # (n_global + 1,) the global command (one choice each)
    may_zero: bool           # some probability can be 0 (such updates are dropped)
    range_safe: bool         # no update can leave its variable's range (shown statically)
    fix_deadlocks: bool
    tol: float
    index: dict              # variable name -> column, for closures
    isbool: dict
    word: Any
    shift: Any
    mask: Any
    low: Any
    lowf: Any
    highf: Any
    key_weights: Any
    max_level: int           # the largest level the builder gives the thin step
    table: Any               # keys seen (a direct-mapped cache; see fresh)

    TABLE_BITS = 18

    # ------------------------------------------------------------------ per level
    def decode(self, packed: np.ndarray) -> np.ndarray:
        """The rows ``X`` of packed states: the variable values as float64, then a column
        of ones."""
        X = np.empty((packed.shape[0], self.n1))
        X[:, :self.nv] = ((packed[:, self.word] >> self.shift) & self.mask) + self.low
        X[:, self.nv] = 1.0
        return X

    def keys(self, X: np.ndarray) -> np.ndarray:
        """The packed state of each row (float64 when it has at most 52 bits, else int64),
        equal exactly when the rows are -- within the variables' ranges (see check)."""
        if self.key_weights is not None:
            return np.dot(X, self.key_weights)
        ints = (X[:, :self.nv] - self.lowf).astype(np.int64)
        ints <<= self.shift
        return ints.sum(axis=1)

    def check(self, X: np.ndarray) -> None:
        """Fallback when a value in rows ``X`` is outside its variable's range (the general
        step names the command and the state)."""
        V = X[:, :self.nv]
        if not ((V >= self.lowf) & (V <= self.highf)).all():
            raise Fallback

    def _columns(self, X):
        return _XCols(X, self.index, self.isbool)

    def expand(self, X: np.ndarray):
        """One level of rows ``X``: (parent row, global update, successor rows, probability)
        of every transition, ordered by parent, then by choice, then by update
        (zero-probability updates dropped; a deadlock gets a self-loop, update index
        ``self.n_global``)."""
        return self._expand(X, _dot(X, self.M))

    def _expand(self, X: np.ndarray, V: np.ndarray):
        m = X.shape[0]
        cols = None
        nfa = self.n_fn_atoms
        if nfa:
            nV = V.shape[1]
            T = np.empty((m, nV + nfa), np.float32)
            np.less_equal(V, 0.0, out=T[:, :nV])
            cols = self._columns(X)
            for j, fn in enumerate(self.fn_atoms):
                T[:, nV + j] = self._call(fn, cols)
        else:
            # all of X @ M compared (contiguous); G is zero past the atoms
            T = np.less_equal(V, 0.0, out=np.empty(V.shape, np.float32))
        en = _dot(T, self.G) == self.kk         # float32: small integers, exact
        ts, tu = en.nonzero()
        if self.may_zero and np.bincount(ts, minlength=m).min(initial=1) == 0:
            # a deadlock (told apart from a state whose updates all have probability 0,
            # which has no row); without zero probabilities the builder finds deadlocks
            # among the explored states at the end of the step
            if not self.fix_deadlocks:
                raise Fallback
            has = np.zeros(m, bool)
            has[ts] = True
            en = np.concatenate([en, ~has[:, None]], axis=1)
            ts, tu = en.nonzero()
        if self.poison is not None and self.poison.take(tu).any():
            raise Fallback
        if self.FCOL is None:
            p = self.P.take(tu)
        else:
            cols = cols if cols is not None else self._columns(X)
            npf = self.consts.size + len(self.fn_probs)
            PF = np.empty((m, npf))
            PF[:, :self.consts.size] = self.consts
            for j, fn in enumerate(self.fn_probs):
                PF[:, self.consts.size + j] = self._call(fn, cols)
            F = PF.take(self.FCOL.take(tu, axis=0) + (ts * npf)[:, None])
            if not (F >= 0).all():
                raise Fallback
            p = F[:, 0]
            for j in range(1, F.shape[1]):
                p = p * F[:, j]
            B = np.zeros((m, len(self.sums) + 1))
            for i, cols_p in enumerate(self.sums):
                # a command's state-dependent probabilities must sum to 1 where it is used
                # (summed in the general step's order)
                tot = PF[:, cols_p[0]]
                for c in cols_p[1:]:
                    tot = tot + PF[:, c]
                B[:, i + 1] = ~(np.abs(tot - 1.0) <= self.tol)
            if B.take(self.BCOL.take(tu, axis=0) + (ts * B.shape[1])[:, None]).any():
                raise Fallback
        if self.may_zero:
            keep = p != 0
            if not keep.all():
                ts, tu, p = ts[keep], tu[keep], p[keep]
        if self.fn_vals:
            cols = cols if cols is not None else self._columns(X)
            Fv = np.empty((m, len(self.fn_vals)))
            for j, fn in enumerate(self.fn_vals):
                Fv[:, j] = self._call(fn, cols)
            V = np.concatenate([V, Fv], axis=1)
        idx = self.SRC.take(tu, axis=0)
        idx += (ts * self.width)[:, None]
        return ts, tu, V.take(idx), p

    def shifted(self, X: np.ndarray, d: np.ndarray, K: int):
        """The expansion of rows ``X`` and of their shifts ``X + j d`` (j = 1..K) at once,
        when the plan is linear (no closures): the atoms, hence the enabled updates and
        their probabilities, are those of ``X`` as long as no atom changes its truth
        value, and a successor of ``X + j d`` is ``X``'s successor plus ``j`` times the
        update's shift (a variable assigned a constant does not move).  Returns (parent
        row, global update, successor key, the key's shift per j, probability) of X's
        transitions (as :meth:`expand`) and the largest K' <= K for which this holds
        (successors in range); or None (K' = 0)."""
        V = _dot(X, self.M)
        df = np.zeros(self.n1)
        df[:self.nv] = d
        dM = np.dot(df, self.M)                 # the shift of every column of V
        c = np.flatnonzero(dM[:self.na])
        if c.size:
            # atom v + j dm <= 0 (integers) keeps its truth value while
            #   dm > 0, v <= 0:  j <= floor(-v / dm);   dm < 0, v > 0:  j <= ceil(v / -dm) - 1
            v = V[:, c].astype(np.int64)
            dm = dM[c].astype(np.int64)
            big = np.int64(K)
            with np.errstate(divide="ignore"):
                lim = np.where(dm > 0, np.where(v <= 0, (-v) // np.maximum(dm, 1), big),
                               np.where(v > 0, -((-v) // np.maximum(-dm, 1)) - 1, big))
            K = min(K, int(lim.min()))
        if K < 1:
            return None
        ts, tu, Xc, p = self._expand(X, V)
        D = dM.take(self.SRC.take(tu, axis=0))  # (transitions, n1): the successors' shifts
        if not self.range_safe:
            self.check(Xc)
            Xs, Ds = Xc[:, :self.nv], D[:, :self.nv]
            up, dn = Ds > 0, Ds < 0
            if up.any():
                K = min(K, int(((self.highf - Xs)[up] // Ds[up]).min()))
            if dn.any():
                K = min(K, int(((Xs - self.lowf)[dn] // -Ds[dn]).min()))
            if K < 1:
                return None
        if self.key_weights is not None:
            k = np.dot(Xc, self.key_weights).astype(np.int64)
            dk = np.dot(D, self.key_weights).astype(np.int64)   # the ones column: 0
        else:
            k = self.keys(Xc)
            dk = (D[:, :self.nv].astype(np.int64) << self.shift).sum(axis=1)
        return ts, tu, k, dk, p, K

    def key_shift(self, d: np.ndarray) -> int:
        """The change of a packed key when the variables change by ``d``."""
        return int((d.astype(np.int64) << self.shift).sum())

    @staticmethod
    def _call(fn, cols):
        try:
            with np.errstate(all="ignore"):
                return fn(cols)
        except Exception as e:      # the general step decides
            raise Fallback from e

    def remember(self, k: np.ndarray) -> None:
        """Enter keys into the table of keys seen."""
        self.table[self._slots(k)] = k

    def fresh(self, k: np.ndarray) -> np.ndarray:
        """Positions (ascending) of the first occurrences in ``k`` of keys not seen before
        (entered into the table).  The table is a direct-mapped cache of keys seen earlier
        in the exploration (a newer key may evict an older one): a key found there occurred
        before, so its node repeats a subtree; a key missing from it is expanded (a repeat
        the cache forgot costs some work, never a state)."""
        m = k.size
        if m == 1:
            first = np.ones(1, bool)
        elif m <= 64:
            first = (k[:, None] == k).argmax(axis=1) == _ARANGE[:m]
        else:
            _, f = np.unique(k, return_index=True)
            first = np.zeros(m, bool)
            first[f] = True
        h = self._slots(k)
        first &= self.table.take(h) != k
        eidx = np.flatnonzero(first)
        self.table[h.take(eidx)] = k.take(eidx)
        return eidx

    def _slots(self, k: np.ndarray) -> np.ndarray:
        h = k.view(np.uint64) * _GOLDEN
        h >>= _SLOT_SHIFT
        return h


def predict(plan: ThinPlan, hist: list, budget: int):
    """A guess of the breadth-first levels after ``hist[-1]`` (``hist``: the last levels,
    packed rows, oldest first) when the last 2P levels repeat with a constant shift ``d``
    of the variables, ``L[t-P+q] = L[t-2P+q] + d`` state for state (q = 1..P), for the
    smallest such period P <= SPEC_PERIOD (brp's levels do, P = 12, ``i`` up by 2): the
    pattern continued, ``L[t+(j-1)P+q] = L[t-P+q] + j d`` for j = 1..K, as many periods as
    fit in ``budget`` states with every value in its range.  Returns (the rows ``X`` of
    the last P levels, their packed keys, d, K, the P level sizes) or None.  Only a guess:
    builder._spec_step checks it against the real successors."""
    if plan.n_fn_atoms or plan.fn_vals or plan.FCOL is not None:
        return None                 # ThinPlan.shifted needs everything linear
    sizes = [h.shape[0] for h in hist]
    L = len(sizes)
    cands = [P for P in range(1, min(SPEC_PERIOD, (L - 1) // 2) + 1)
             if sizes[L - P:] == sizes[L - 2 * P:L - P]]
    if not cands:
        return None
    P_max = cands[-1]
    packed = np.concatenate(hist[L - 2 * P_max:])
    Xh = plan.decode(packed)
    ends = np.cumsum(sizes[L - 2 * P_max:])
    n = Xh.shape[0]
    for P in cands:
        a = n - int(ends[-P - 1])             # states in the last P levels
        A, B = Xh[n - a:, :plan.nv], Xh[n - 2 * a:n - a, :plan.nv]
        d = A[0] - B[0]
        if not (A - B == d).all():
            continue
        K = max(1, budget // a)
        up, dn = d > 0, d < 0
        if up.any():
            K = min(K, int(((plan.highf[up] - A[:, up].max(axis=0)) // d[up]).min()))
        if dn.any():
            K = min(K, int(((A[:, dn].min(axis=0) - plan.lowf[dn]) // -d[dn]).min()))
        if K < 1:
            return None
        return Xh[n - a:], packed[n - a:, 0], d, K, sizes[L - P:]
    return None


#: OpenBLAS runs a product of m x k and k x n on several threads above m n k = 2^18; on a
#: loaded machine those threads cost milliseconds per call, so products stay below
_BLAS_ONE_THREAD = 1 << 18


def _dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` (np.dot: less overhead than ``@`` on tiny matrices) in row blocks small
    enough for one BLAS thread."""
    m = A.shape[0]
    rows = max(1, _BLAS_ONE_THREAD // max(1, B.shape[0] * B.shape[1]))
    if m <= rows:
        return np.dot(A, B)
    out = np.empty((m, B.shape[1]), np.result_type(A, B))
    for i in range(0, m, rows):
        np.dot(A[i:i + rows], B, out=out[i:i + rows])
    return out


_ARANGE = np.arange(65)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_SLOT_SHIFT = np.uint64(64 - ThinPlan.TABLE_BITS)


# ----------------------------------------------------------------------------- compile
class _Compiler:
    def __init__(self, prog):
        self.prog = prog
        self.comp = prog.comp
        self.var = prog.var
        self.formulas = prog.program.formulas
        self.names = [v.name for v in prog.vars]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.eq: dict = {}           # key -> index (atoms "value = 0")
        self.le: dict = {}           # key -> index (atoms "value <= 0")
        self.fn_atoms: dict = {}     # text -> (index, CExpr)
        self.combos: dict = {}       # key -> index (linear values)
        self.fn_vals: dict = {}      # text -> (index, CExpr)
        self.fn_probs: list = []     # CExpr of state-dependent probabilities

    # -------------------------------------------------------------- expressions
    def kind(self, node):
        try:
            return self.comp.compile(node)
        except Exception:  # noqa: BLE001 - the general step reports it
            return None

    def lin(self, node) -> _Lin | None:
        e = self.kind(node)
        if e is None or e.kind == "double":
            return None
        if e.is_const:
            return _Lin({}, int(e.const))
        t = type(node)
        if t is A.Ident:
            if node.name in self.var:
                return _Lin({node.name: 1}, 0)
            f = self.formulas.get(node.name)
            return None if f is None else self.lin(f)
        if t is A.Neg:
            a = self.lin(node.operand)
            return None if a is None else _Lin({k: -v for k, v in a.coef.items()}, -a.const)
        if t is A.Not:
            a = self.lin(node.operand)
            return None if a is None else _Lin({k: -v for k, v in a.coef.items()},
                                                1 - a.const)
        if t is A.BinOp and node.op in ("+", "-", "*"):
            a, b = self.lin(node.left), self.lin(node.right)
            if a is None or b is None:
                return None
            if node.op == "*":
                if a.coef and b.coef:
                    return None
                if a.coef:
                    a, b = b, a
                return _Lin({k: a.const * v for k, v in b.coef.items()}, a.const * b.const)
            s = 1 if node.op == "+" else -1
            coef = dict(a.coef)
            for k, v in b.coef.items():
                coef[k] = coef.get(k, 0) + s * v
            return _Lin(coef, a.const + s * b.const)
        return None

    def literal(self, node):
        """(("eq"|"le"|"fn", index), positive) of a guard conjunct, or None for a constant."""
        t = type(node)
        if t is A.Not:
            r = self.literal(node.operand)
            return None if r is None else (r[0], not r[1])
        if t is A.Ident and node.name in self.formulas and node.name not in self.var:
            return self.literal(self.formulas[node.name])
        if t is A.Ident and node.name in self.var:
            return ("eq", self._atom(self.eq, _Lin({node.name: 1}, -1), True)), True
        if t is A.BinOp and node.op in _CMP_OPS:
            a, b = self.lin(node.left), self.lin(node.right)
            if a is not None and b is not None:
                d = _Lin(dict(a.coef), a.const)
                for k, v in b.coef.items():
                    d.coef[k] = d.coef.get(k, 0) - v
                d.const -= b.const
                neg = _Lin({k: -v for k, v in d.coef.items()}, -d.const)
                if node.op == "=":
                    return ("eq", self._atom(self.eq, d, True)), True
                if node.op == "!=":
                    return ("eq", self._atom(self.eq, d, True)), False
                if node.op == "<=":
                    return ("le", self._atom(self.le, d, False)), True
                if node.op == "<":
                    return ("le", self._atom(self.le, _Lin(d.coef, d.const + 1), False)), True
                if node.op == ">=":
                    return ("le", self._atom(self.le, neg, False)), True
                return ("le", self._atom(self.le, _Lin(neg.coef, neg.const + 1), False)), True
        e = self.kind(node)
        if e is None or e.kind != "bool":
            raise Fallback
        if e.is_const:
            if bool(e.const):
                return None
            raise Fallback       # never true: such commands are dropped before
        text = str(node)
        if text not in self.fn_atoms:
            self.fn_atoms[text] = (len(self.fn_atoms), e)
        return ("fn", self.fn_atoms[text][0]), True

    def _atom(self, table, lin: _Lin, canonical_sign: bool) -> int:
        if canonical_sign:
            first = next((v for _, v in sorted(lin.coef.items()) if v), 0)
            if first < 0:
                lin = _Lin({k: -v for k, v in lin.coef.items()}, -lin.const)
        key = lin.key()
        if key not in table:
            table[key] = len(table)
        return table[key]

    def combo(self, a: _Lin):
        """The value reference of a linear expression."""
        key = a.key()
        if key not in self.combos:
            self.combos[key] = len(self.combos)
        return ("combo", self.combos[key])

    def value(self, node, target):
        """The column reference of an assigned value: ("var", i), ("combo", i),
        ("atom", literal ref) or ("fn", i)."""
        a = self.lin(node)
        if a is not None:
            nz = {k: v for k, v in a.coef.items() if v}
            if len(nz) == 1 and a.const == 0 and next(iter(nz.values())) == 1:
                return ("var", self.index[next(iter(nz))])
            key = _Lin(nz, a.const).key()
            if key not in self.combos:
                self.combos[key] = len(self.combos)
            return ("combo", self.combos[key])
        if target.kind == "bool":
            try:
                lit = self.literal(node)
            except Fallback:
                lit = None
            if lit is not None:
                return ("lit", lit)
        e = self.kind(node)
        if e is None:
            raise Fallback
        text = str(node)
        if text not in self.fn_vals:
            self.fn_vals[text] = (len(self.fn_vals), e)
        return ("fn", self.fn_vals[text][0])

    # -------------------------------------------------------------- static range safety
    def bounds(self, cmd_literals):
        """Per variable [low, high] under a command's own single-variable guard literals."""
        b = {v.name: [v.low, v.high] for v in self.prog.vars}
        for (kind, i), pos in cmd_literals:
            if kind == "fn" or not pos:
                continue
            coef, const = self.atom_key[(kind, i)]
            if len(coef) != 1:
                continue
            (name, a), = coef
            lo, hi = b[name]
            if kind == "eq":                  # a x + c = 0
                if (-const) % a == 0:
                    lo, hi = max(lo, -const // a), min(hi, -const // a)
                else:
                    lo, hi = 1, 0
            elif a > 0:                       # a x + c <= 0  ->  x <= floor(-c / a)
                hi = min(hi, (-const) // a)
            else:                             # x >= -c / a = c / -a, rounded up
                lo = max(lo, -((-const) // (-a)))
            b[name] = [lo, hi]
        return b

    def interval(self, node, b):
        """An interval containing the values of ``node`` under bounds ``b``, or None."""
        a = self.lin(node)
        if a is not None:
            lo = hi = a.const
            for k, v in a.coef.items():
                x, y = b[k]
                lo += min(v * x, v * y)
                hi += max(v * x, v * y)
            return lo, hi
        e = self.kind(node)
        if e is not None and e.kind == "bool":
            return 0, 1
        t = type(node)
        if t is A.Ident and node.name in self.formulas:
            return self.interval(self.formulas[node.name], b)
        if t is A.Func and node.name in ("min", "max") and node.args:
            parts = [self.interval(x, b) for x in node.args]
            if any(p is None for p in parts):
                return None
            f = min if node.name == "min" else max
            return f(p[0] for p in parts), f(p[1] for p in parts)
        if t is A.Ite:
            x, y = self.interval(node.then, b), self.interval(node.orelse, b)
            if x is None or y is None:
                return None
            return min(x[0], y[0]), max(x[1], y[1])
        return None


def compile_thin(prog, n_cmds: int, dead_group: int, fix_deadlocks: bool) -> ThinPlan | None:
    """The :class:`ThinPlan` of a prepared program (builder ``_Program``), or None when the
    program is outside its scope: interval probabilities, too many global updates or
    closures, values beyond float64's exact integers, or a synchronised command whose
    update could fail (a value out of range, a state-dependent probability) in a state
    where its partners are not enabled -- the general step reports that, the thin one
    would not see it."""
    if prog.interval or prog.n_words != 1:
        return None
    # global commands: unlabelled ones (group = command id), then per pattern the
    # combinations (group = n_cmds + pattern index)
    sizes = [len(c.updates) for c in prog.unlabelled]
    for _, per in prog.patterns:
        if all(per):
            n = 1
            for lst in per:
                n *= sum(len(c.updates) for c in lst)
            sizes.append(n)
    if sum(sizes) > MAX_GLOBAL:
        return None
    if any(max(abs(v.low), abs(v.high)) > _EXACT / 64 for v in prog.vars):
        return None
    try:
        return _compile(prog, n_cmds, dead_group, fix_deadlocks)
    except (Fallback, RecursionError):
        return None


def _compile(prog, n_cmds, dead_group, fix_deadlocks):
    cc = _Compiler(prog)
    nv = len(prog.vars)
    gcmds: list[tuple[int, list]] = [(c.id, [c]) for c in prog.unlabelled]
    for ai, (_, per) in enumerate(prog.patterns):
        if all(per):
            for combo in itertools.product(*per):
                gcmds.append((n_cmds + ai, list(combo)))
    # commands the general step evaluates on their own enabled states, which the thin step
    # sees only through their global updates: unlabelled ones and those of one-module
    # patterns see the same states; the others ("solo": synchronised, or blocked) must not
    # be able to fail where their partners are not enabled
    direct = {c.id for c in prog.unlabelled}
    for _, per in prog.patterns:
        if len(per) == 1:
            direct.update(c.id for c in per[0])
    lits: dict[int, list] = {}                  # command id -> its guard literals
    srcs: dict[tuple, list] = {}                # (command id, update) -> [(var index, ref)]
    probs: dict[tuple, object] = {}             # (command id, update) -> float or ("fn", i)
    poison = set()                              # constant probabilities that are invalid
    state_probs = set()                         # commands with state-dependent ones
    for c in prog.cmds:
        ls = []
        for conj in _conjuncts(c.source.guard):
            r = cc.literal(conj)
            if r is not None:
                ls.append(r)
        lits[c.id] = ls
        total = 0.0
        for j, ((pe, assigns), upd) in enumerate(zip(c.updates, c.source.updates)):
            if isinstance(pe, tuple):
                raise Fallback
            if pe.is_const:
                pc = float(pe.const)
                probs[c.id, j] = pc
                total = total + pc
                if pc < 0:
                    poison.add(c.id)
            else:
                probs[c.id, j] = ("fn", len(cc.fn_probs))
                cc.fn_probs.append(pe)
                state_probs.add(c.id)
            if len(assigns) != len(upd.assignments):
                raise Fallback
            srcs[c.id, j] = [(cc.index[v.name], cc.value(ex, v))
                             for (v, _), (_, ex) in zip(assigns, upd.assignments)]
        if c.id not in state_probs and not abs(total - 1.0) <= 1e-6:
            poison.add(c.id)
    solo = {c.id for c in prog.cmds if c.id not in direct}
    if solo & (poison | state_probs):
        raise Fallback
    if len(cc.fn_atoms) + len(cc.fn_vals) + len(cc.fn_probs) > MAX_CLOSURES:
        raise Fallback
    eq_keys = sorted(cc.eq, key=cc.eq.get)
    le_keys = sorted(cc.le, key=cc.le.get)
    cc.atom_key = {("eq", i): k for i, k in enumerate(eq_keys)}
    cc.atom_key.update({("le", i): k for i, k in enumerate(le_keys)})
    # static range safety: a solo command must be safe; when every command is, no
    # range check is needed at all
    range_safe = True
    for c in prog.cmds:
        b = cc.bounds(lits[c.id])
        if any(lo > hi for lo, hi in b.values()):
            continue                            # never enabled
        safe = all(
            (iv := cc.interval(ex, b)) is not None and v.low <= iv[0] and iv[1] <= v.high
            for (_, assigns), upd in zip(c.updates, c.source.updates)
            for (v, _), (_, ex) in zip(assigns, upd.assignments))
        if not safe:
            if c.id in solo:
                raise Fallback
            range_safe = False
    # atoms: every linear literal becomes one or two atoms "value <= 0" (integers):
    # x = 0 is (x <= 0) & (-x <= 0); x != 0 is (x + 1 <= 0) + (-x + 1 <= 0), exclusive,
    # so that the count of true atoms is 1; !(x <= 0) is -x + 1 <= 0
    le_col: dict = {}

    def le(coef, const):
        key = (tuple(sorted((k, v) for k, v in coef if v)), const)
        if key not in le_col:
            le_col[key] = len(le_col)
        return ("le", le_col[key])

    def neg(coef):
        return tuple((k, -v) for k, v in coef)

    def terms(lit):
        """([(atom, coefficient)], k): the literal holds where sum(coef * atom) == k."""
        (kind, i), pos = lit
        if kind == "fn":
            return ([(("fn", i), 1 if pos else -1)], 1 if pos else 0)
        coef, const = cc.atom_key[kind, i]
        if kind == "le":
            return ([(le(coef, const), 1)] if pos else
                    [(le(neg(coef), -const + 1), 1)], 1)
        if pos:
            return [(le(coef, const), 1), (le(neg(coef), -const), 1)], 2
        return [(le(coef, const + 1), 1), (le(neg(coef), -const + 1), 1)], 1

    cmd_terms = {cid: [terms(lit) for lit in ls] for cid, ls in lits.items()}
    # a boolean assigned a literal's value (fs' = (i=1)) splits its global update into
    # variants, one per truth value (exclusive; the same choice and update position)
    zero = cc.combo(_Lin({}, 0))
    one = cc.combo(_Lin({}, 1))
    for refs in srcs.values():                 # every atom exists before the layout
        for _, ref in refs:
            if ref[0] == "lit":
                terms(ref[1])
                terms((ref[1][0], not ref[1][1]))
    na, nfa = len(le_col), len(cc.fn_atoms)
    nc, nfv = len(cc.combos), len(cc.fn_vals)
    nV = na + nv + 1 + nc                       # the columns of X @ M

    def tcol(atom):
        return atom[1] if atom[0] == "le" else nV + atom[1]

    plan = ThinPlan()
    plan.nv, plan.n1, plan.na = nv, nv + 1, na
    plan.n_fn_atoms = nfa
    M = np.zeros((nv + 1, nV))
    span = max(max(abs(v.low), abs(v.high)) for v in prog.vars) if nv else 0
    for (coef, const), j in list(le_col.items()) + [(k, na + nv + 1 + j) for k, j in
                                                     cc.combos.items()]:
        if sum(abs(v) for _, v in coef) * span + abs(const) > _EXACT:
            raise Fallback
        for name, v in coef:
            M[cc.index[name], j] = v
        M[nv, j] = const
    M[np.arange(nv + 1), na + np.arange(nv + 1)] = 1.0
    plan.M = M
    plan.fn_atoms = [e.fn for _, (i, e) in sorted(cc.fn_atoms.items(), key=lambda t: t[1][0])]
    plan.fn_vals = [e.fn for _, (i, e) in sorted(cc.fn_vals.items(), key=lambda t: t[1][0])]
    plan.fn_probs = [e.fn for e in cc.fn_probs]
    plan.index = cc.index
    plan.isbool = {v.name: v.kind == "bool" for v in prog.vars}
    plan.width = nV + nfv

    def ref_col(ref):
        kind, i = ref[0], ref[1]
        if kind == "var":
            return na + i
        if kind == "combo":
            return na + nv + 1 + i
        return nV + i

    # the global updates, in the general step's order of choices and updates
    n_t = nV + nfa
    identity = [na + i for i in range(nv + 1)]
    rows_src, rows_p, rows_g, rows_c, rows_poison, rows_f, rows_parts = \
        [], [], [], [], [], [], []
    G_cols, kk = [], []
    for gi, (grp, parts) in enumerate(gcmds):
        g = np.zeros(n_t)
        k = 0
        for c in parts:
            for ts_, kl in cmd_terms[c.id]:
                for atom, coef in ts_:
                    g[tcol(atom)] += coef
                k += kl
        poisoned = any(c.id in poison for c in parts)
        for js in itertools.product(*[range(len(c.updates)) for c in parts]):
            factors = []
            refs = []
            for c, j in zip(parts, js):
                refs += srcs[c.id, j]
                factors.append(probs[c.id, j])
            p = 0.0
            if all(not isinstance(f, tuple) for f in factors):
                p = factors[0]
                for f in factors[1:]:
                    p = p * f
            lit_refs = sorted({ref[1] for _, ref in refs if ref[0] == "lit"})
            if len(lit_refs) > 4:
                raise Fallback
            for truth in itertools.product((True, False), repeat=len(lit_refs)):
                value = dict(zip(lit_refs, truth))
                gv, kv = g.copy(), k
                for lit, t in value.items():
                    ts_, kl = terms(lit if t else (lit[0], not lit[1]))
                    for atom, coef in ts_:
                        gv[tcol(atom)] += coef
                    kv += kl
                src = list(identity)
                for vi, ref in refs:
                    src[vi] = ref_col(ref) if ref[0] != "lit" else \
                        ref_col(one if value[ref[1]] else zero)
                rows_src.append(src)
                rows_p.append(p)
                rows_f.append(factors)
                rows_g.append(grp)
                rows_c.append(gi)
                rows_poison.append(poisoned)
                rows_parts.append([c.id for c in parts])
                G_cols.append(gv)
                kk.append(kv)
    nu = len(rows_src)
    if nu == 0 or nu * max(na + nfa, 1) > MAX_CELLS:
        raise Fallback
    # the deadlock self-loop: update index nu
    rows_src.append(list(identity))
    rows_p.append(1.0)
    rows_f.append([1.0])
    rows_g.append(dead_group)
    rows_c.append(len(gcmds))
    rows_poison.append(False)
    rows_parts.append([])
    plan.n_global = nu
    plan.G = np.ascontiguousarray(np.array(G_cols).reshape(nu, n_t).T, dtype=np.float32)
    plan.kk = np.array(kk, dtype=np.float32)
    if n_t and np.abs(plan.G).sum(axis=0).max() > 1 << 20:
        raise Fallback                          # float32 sums exact below 2^24
    plan.SRC = np.array(rows_src, dtype=np.int64)
    plan.P = np.array(rows_p, dtype=np.float64)
    plan.group = np.array(rows_g, dtype=np.int32)
    plan.gcmd = np.array(rows_c, dtype=np.int64)
    plan.poison = np.array(rows_poison) if any(rows_poison) else None
    plan.fix_deadlocks = fix_deadlocks
    plan.range_safe = range_safe
    plan.tol = 1e-6
    plan.sums = []
    plan.BCOL = plan.FCOL = plan.consts = None
    if cc.fn_probs:
        consts: dict[float, int] = {}

        def const_col(x):
            if x not in consts:
                consts[x] = len(consts)
            return consts[x]
        for fs in rows_f:
            for f in fs:
                if not isinstance(f, tuple):
                    const_col(f)
        const_col(1.0)
        nk = len(consts)
        r = max(len(f) for f in rows_f)
        FCOL = np.empty((nu + 1, r), np.int64)
        for u, fs in enumerate(rows_f):
            cols = [(nk + f[1]) if isinstance(f, tuple) else const_col(f) for f in fs]
            FCOL[u] = cols + [const_col(1.0)] * (r - len(cols))
        bad_of = {}
        for c in prog.cmds:
            if c.id in state_probs:
                ps = [probs[c.id, j] for j in range(len(c.updates))]
                bad_of[c.id] = len(plan.sums) + 1
                plan.sums.append([(nk + x[1]) if isinstance(x, tuple) else const_col(x)
                                  for x in ps])
        BCOL = np.zeros((nu + 1, r), np.int64)
        for u, ids in enumerate(rows_parts):
            flags = [bad_of[cid] for cid in ids if cid in bad_of]
            BCOL[u, :len(flags)] = flags
        plan.FCOL, plan.BCOL = FCOL, BCOL
        plan.consts = np.array(sorted(consts, key=consts.get), dtype=np.float64)
    plan.may_zero = bool(cc.fn_probs) or bool((plan.P == 0).any())
    # packing
    plan.word = np.array([v.word for v in prog.vars], dtype=np.int64)
    plan.shift = np.array([v.shift for v in prog.vars], dtype=np.int64)
    plan.mask = np.array([v.mask for v in prog.vars], dtype=np.int64)
    plan.low = np.array([v.low for v in prog.vars], dtype=np.int64)
    plan.lowf = plan.low.astype(np.float64)
    plan.highf = np.array([v.high for v in prog.vars], dtype=np.float64)
    plan.key_weights = None
    if prog.bits <= 52:
        w = np.zeros(nv + 1)
        w[:nv] = [float(1 << int(x)) for x in plan.shift]
        w[nv] = -float(sum(int(lo) << int(sh) for lo, sh in zip(plan.low, plan.shift)))
        plan.key_weights = w
        plan.table = np.full(1 << plan.TABLE_BITS, np.nan)
    else:
        plan.table = np.full(1 << plan.TABLE_BITS, -1, np.int64)
    return plan


def _conjuncts(node):
    if isinstance(node, A.BinOp) and node.op == "&":
        yield from _conjuncts(node.left)
        yield from _conjuncts(node.right)
    else:
        yield node

"""Frozen explicit models: :class:`Dtmc` and :class:`Mdp` over CSR float64 matrices.

An MDP's rows are *choices*; ``group_starts`` (length n+1) maps state ``s`` to the rows
``group_starts[s]:group_starts[s+1]``.  A DTMC is the special case with one row per state.
Everything is validated once, at construction, and the arrays are made read-only so a model
can be shared between threads and cached safely.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from .._display import MAX_ITEMS, html_table, short_list
from ..errors import ModelError

if TYPE_CHECKING:
    from .scheduler import MemoryScheduler, Scheduler

DEFAULT_ROW_TOLERANCE = 1e-6
#: where a builder may leave a layering hint on a model it makes (``object.__setattr__``):
#: an integer array, one entry per state, that strictly decreases along every transition
#: other than a self-loop (e.g. from a time variable).  The engine's acyclic backward
#: pass checks it (one comparison per entry) and takes it as its layers instead of
#: searching the graph for them; a hint that does not hold is ignored.  Induced chains
#: keep it.
LAYER_HINT = "_layer_hint"


class ModelArgs(TypedDict, total=False):
    """Keyword arguments every model constructor takes (Dtmc, Mdp and the interval models),
    for passing them on together."""

    initial_states: npt.ArrayLike
    labels: Mapping[str, npt.ArrayLike] | None
    rewards: Mapping[str, RewardModel | npt.ArrayLike] | None
    valuations: Valuations | None
    row_tolerance: float
    fix_deadlocks: bool


def _labels_in(labels: Mapping[str, npt.ArrayLike] | None) -> dict[str, np.ndarray]:
    """Labels as a constructor takes them (boolean masks or state indices) as arrays (the
    model validates them)."""
    return {k: np.asarray(v) for k, v in (labels or {}).items()}


def _rewards_in(rewards: Mapping[str, RewardModel | npt.ArrayLike] | None
                ) -> dict[str, RewardModel]:
    """Rewards as a constructor takes them (a RewardModel, or the state rewards)."""
    return {k: v if isinstance(v, RewardModel) else RewardModel(state=np.asarray(v, float))
            for k, v in (rewards or {}).items()}


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class RewardModel:
    """One named reward structure.

    ``state`` has one entry per state (collected when the state is left); ``action`` has one
    entry per choice (row).  Transition rewards are reduced to ``action`` on load.
    Either may be ``None``.
    """

    state: np.ndarray | None = None
    action: np.ndarray | None = None

    def per_row(self, row_state: np.ndarray) -> np.ndarray:
        """Expected reward of taking each row: state reward of its state plus action reward."""
        out = np.zeros(len(row_state))
        if self.state is not None:
            out += self.state[row_state]
        if self.action is not None:
            out += self.action
        return out


def _narrow_int(col: np.ndarray) -> np.ndarray:
    """``col`` as the narrowest signed integer type that holds its values."""
    if col.size == 0:
        return col.astype(np.int64)
    lo, hi = int(col.min()), int(col.max())
    for t in (np.int8, np.int16, np.int32):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return col.astype(t, copy=False)
    return col.astype(np.int64, copy=False)


@dataclass(frozen=True)
class Valuations:
    """Named integer/boolean variables per state, in declaration order (PRISM ``.sta``).

    Integer columns are stored in the narrowest integer type holding their values (a model
    with millions of states and dozens of variables would otherwise spend most of its memory
    here); ``valuations[name]`` gives them as ``int64`` (so arithmetic on them cannot
    overflow), :meth:`raw` as stored."""

    names: tuple[str, ...]
    columns: Mapping[str, np.ndarray]

    def __post_init__(self):
        cols = {}
        for name in self.names:
            col = np.asarray(self.columns[name])
            if col.dtype != np.bool_:
                col = _narrow_int(col if col.dtype.kind in "iu" else col.astype(np.int64))
            cols[name] = _readonly(col)
        object.__setattr__(self, "columns", cols)

    def __getitem__(self, name: str) -> np.ndarray:
        col = self.columns[name]
        if col.dtype == np.bool_ or col.dtype == np.int64:
            return col
        return _readonly(col.astype(np.int64))

    def raw(self, name: str) -> np.ndarray:
        """The column as stored (bool, or the narrowest integer type), read-only."""
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def is_bool(self, name: str) -> bool:
        return self.columns[name].dtype == np.bool_

    def __len__(self) -> int:
        return len(self.names)

    @property
    def n_states(self) -> int:
        return len(self.columns[self.names[0]]) if self.names else 0

    def row(self, state: int) -> dict[str, int | bool]:
        """The valuation of one state as a dict (for display)."""
        return {n: self.columns[n][state].item() for n in self.names}

    def subset(self, states: np.ndarray) -> Valuations:
        return Valuations(self.names, {n: self.columns[n][states] for n in self.names})


class ModelStructure:
    """The graph of a model, shared by :class:`Model` and the interval models: the state of
    each row, the transpose, the state graph, predecessors, labels and choices.  Subclasses
    provide ``transitions`` (rows x states), ``group_starts``, ``labels`` and ``n_states``."""

    if TYPE_CHECKING:
        @property
        def transitions(self) -> sp.csr_matrix: ...

        group_starts: np.ndarray
        labels: Mapping[str, np.ndarray]

        @property
        def n_states(self) -> int: ...

    @property
    def row_state(self) -> np.ndarray:
        """The state owning each row (length n_choices)."""
        rs = self.__dict__.get("_row_state")
        if rs is None:
            n = self.n_states   # int32 below 2^31 states: half the memory on the large models
            rs = _readonly(np.repeat(np.arange(n, dtype=np.int32 if n < 2**31 - 1 else np.int64),
                                     np.diff(self.group_starts)))
            object.__setattr__(self, "_row_state", rs)
        return rs

    @property
    def transposed(self) -> sp.csr_matrix:
        """``transitions.T`` in CSR (state x row): the predecessors of each state."""
        t = self.__dict__.get("_transposed")
        if t is None:
            t = self.transitions.T.tocsr()
            object.__setattr__(self, "_transposed", t)
        return t

    def state_graph(self) -> sp.csr_matrix:
        """Boolean state-to-state adjacency (n x n) over all choices."""
        g = self.__dict__.get("_state_graph")
        if g is None:
            P = self.transitions
            rows = self.row_state[np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))]
            g = sp.csr_matrix((np.ones(P.nnz), (rows, P.indices)),
                              shape=(self.n_states, self.n_states))
            g.sum_duplicates()
            g.data[:] = 1.0
            object.__setattr__(self, "_state_graph", g)
        return g

    def predecessors(self, state: int) -> np.ndarray:
        """States with a transition into ``state``."""
        return np.flatnonzero(self.state_graph()[:, state].toarray().ravel())

    def label(self, name: str) -> np.ndarray:
        try:
            return self.labels[name]
        except KeyError:
            from ..errors import UnknownNameError
            raise UnknownNameError(f"unknown label {name!r}; labels are "
                                   f"{', '.join(sorted(self.labels)) or 'none'}",
                                   name=name, known=sorted(self.labels)) from None

    def choices_of(self, state: int) -> range:
        return range(int(self.group_starts[state]), int(self.group_starts[state + 1]))


@dataclass(frozen=True, eq=False)
class Model(ModelStructure):
    """Common part of :class:`Dtmc` and :class:`Mdp`.  Use those classes, not this one."""

    transitions: sp.csr_matrix
    group_starts: np.ndarray
    initial_states: np.ndarray
    labels: Mapping[str, np.ndarray] = field(default_factory=dict)
    rewards: Mapping[str, RewardModel] = field(default_factory=dict)
    valuations: Valuations | None = None
    action_labels: np.ndarray | None = None
    row_tolerance: float = DEFAULT_ROW_TOLERANCE
    fix_deadlocks: bool = False
    #: how many deadlock states got a self-loop at construction (with ``fix_deadlocks``)
    n_fixed_deadlocks: int = 0

    kind = "model"

    # ----------------------------------------------------------------- construction
    def __post_init__(self):
        P = self.transitions
        if not sp.issparse(P):
            P = sp.csr_matrix(np.asarray(P, dtype=float))
        # a matrix its builder hands over (mcadas.prism marks it) is taken without a copy
        P = sp.csr_matrix(P, dtype=np.float64, copy=not getattr(P, "_mcadas_owned", False))
        gs = np.asarray(self.group_starts, dtype=np.int64)
        n = P.shape[1]
        if gs.ndim != 1 or len(gs) != n + 1:
            raise ModelError(f"group_starts must have length n_states+1 = {n + 1}, got {gs.size}")
        if gs[0] != 0 or gs[-1] != P.shape[0]:
            raise ModelError(f"group_starts must start at 0 and end at the number of rows "
                             f"{P.shape[0]}, got {gs[0]}..{gs[-1]}")
        counts = np.diff(gs)
        if (counts < 0).any():
            s = int(np.flatnonzero(counts < 0)[0])
            raise ModelError(f"group_starts decreases at state {s}", state=s)
        P.sum_duplicates()
        P.eliminate_zeros()
        P.sort_indices()
        action_labels = self.action_labels
        fixed = 0
        # Deadlocks: states without any choice (MDP) or with an empty row (DTMC).
        row_nnz = np.diff(P.indptr)
        empty_groups = counts == 0
        if self.kind == "dtmc":
            empty_state = row_nnz == 0
        else:
            empty_state = empty_groups.copy()
        bad_rows = np.flatnonzero(row_nnz == 0)
        if empty_state.any() or (self.kind == "mdp" and bad_rows.size):
            if not self.fix_deadlocks:
                if empty_state.any():
                    s = int(np.flatnonzero(empty_state)[0])
                    raise ModelError(
                        f"state {s} has no outgoing transition (deadlock); "
                        f"{int(empty_state.sum())} such states. Add self-loops or build with "
                        f"fix_deadlocks=True", state=s)
                r = int(bad_rows[0])
                raise ModelError(f"choice (row) {r} has no successor", row=r)
            P, gs, action_labels, fixed = _fix_deadlocks(P, gs, action_labels, empty_state)
            counts = np.diff(gs)
            row_nnz = np.diff(P.indptr)
            bad_rows = np.flatnonzero(row_nnz == 0)
            if bad_rows.size:
                r = int(bad_rows[0])
                raise ModelError(f"choice (row) {r} has no successor", row=r)
        R = P.shape[0]
        if P.nnz and (P.indices.min() < 0 or P.indices.max() >= n):
            raise ModelError("a transition target is out of range")
        data = P.data
        if data.size and (not np.isfinite(data).all()):
            k = int(np.flatnonzero(~np.isfinite(data))[0])
            r = int(np.searchsorted(P.indptr, k, side="right") - 1)
            raise ModelError(f"row {r} has a non-finite probability", row=r,
                             state=int(np.searchsorted(gs, r, side="right") - 1))
        if data.size and ((data < 0) | (data > 1 + self.row_tolerance)).any():
            k = int(np.flatnonzero((data < 0) | (data > 1 + self.row_tolerance))[0])
            r = int(np.searchsorted(P.indptr, k, side="right") - 1)
            s = int(np.searchsorted(gs, r, side="right") - 1)
            raise ModelError(
                f"probability {float(data[k])!r} out of [0, 1] in row {r} (state {s}) "
                f"towards state {P.indices[k]}", row=r, state=s)
        sums = _row_sums(data, P.indptr, row_nnz) if R and data.size else np.zeros(R)
        dev = sums - 1.0
        np.abs(dev, out=dev)
        if R and (dev > self.row_tolerance).any():
            r = int(np.flatnonzero(dev > self.row_tolerance)[0])
            s = int(np.searchsorted(gs, r, side="right") - 1)
            what = "state" if self.kind == "dtmc" else f"choice {r - gs[s]} of state"
            raise ModelError(
                f"probabilities of {what} {s} sum to {float(sums[r])!r}, not 1 "
                f"(tolerance {self.row_tolerance:g})", row=r, state=s)
        # Normalise exactly so contraction arguments hold in floating point.  The rows this
        # changes keep their given values aside (the exact threshold comparisons of the
        # checker read them: mcadas.engine.exact).
        if R:
            rows = sums != 1.0
            if rows.any():
                # only the changed rows' entries (temporaries in proportion to them)
                pos = np.flatnonzero(np.repeat(rows, row_nnz))
                if data.size < 2**31:
                    pos = pos.astype(np.int32)        # kept with the model: half the memory
                object.__setattr__(self, "_given_probabilities", (pos, data[pos]))
                for k in range(0, pos.size, 1 << 20):      # in slices: small temporaries
                    at = pos[k:k + (1 << 20)]
                    data[at] /= sums[np.searchsorted(P.indptr, at, side="right") - 1]
        # the checks' state-sized temporaries go before labels and rewards are copied
        del counts, row_nnz, empty_groups, empty_state, bad_rows, sums, dev
        object.__setattr__(self, "transitions", P)
        object.__setattr__(self, "group_starts", _readonly(gs))
        object.__setattr__(self, "n_fixed_deadlocks", fixed)

        init = np.asarray(self.initial_states)
        if init.dtype == np.bool_:
            if init.shape != (n,):
                raise ModelError(f"initial-state mask has length {init.size}, expected {n}")
            init = np.flatnonzero(init)
        init = np.unique(init.astype(np.int64).ravel())
        if init.size == 0:
            raise ModelError("a model needs at least one initial state")
        if init.min() < 0 or init.max() >= n:
            raise ModelError(f"initial state {int(init.max())} out of range 0..{n - 1}")
        object.__setattr__(self, "initial_states", _readonly(init))

        labels = {}
        for name, mask in dict(self.labels).items():
            m = np.asarray(mask)
            if m.dtype != np.bool_:
                idx = m.astype(np.int64).ravel()
                if idx.size and (idx.min() < 0 or idx.max() >= n):
                    raise ModelError(f"label {name!r} names state {int(idx.max())}, out of "
                                     f"range 0..{n - 1}")
                m = np.zeros(n, bool)
                m[idx] = True
            elif m.shape != (n,):
                raise ModelError(f"label {name!r} has {m.size} entries, expected {n}")
            labels[str(name)] = _readonly(m.copy())
        if "init" not in labels:
            m = np.zeros(n, bool)
            m[init] = True
            labels["init"] = _readonly(m)
        object.__setattr__(self, "labels", labels)

        rewards = {}
        for name, rm in dict(self.rewards).items():
            if not isinstance(rm, RewardModel):
                rm = RewardModel(state=np.asarray(rm, float))
            st = None if rm.state is None else np.asarray(rm.state, float).ravel()
            ac = None if rm.action is None else np.asarray(rm.action, float).ravel()
            if st is not None and st.shape != (n,):
                raise ModelError(f"state rewards {name!r} have {st.size} entries, expected {n}")
            if ac is not None and ac.shape != (R,):
                if fixed and ac.shape == (R - fixed,):
                    raise ModelError(f"action rewards {name!r} given before deadlock fixing")
                raise ModelError(f"action rewards {name!r} have {ac.size} entries, expected {R}")
            for vec, what in ((st, "state"), (ac, "action")):
                if vec is not None and not np.isfinite(vec).all():
                    raise ModelError(f"{what} rewards {name!r} contain a non-finite value")
            rewards[str(name)] = RewardModel(None if st is None else _readonly(st),
                                             None if ac is None else _readonly(ac))
        object.__setattr__(self, "rewards", rewards)

        if self.valuations is not None:
            if not isinstance(self.valuations, Valuations):
                raise ModelError("valuations must be a mcadas.models.Valuations")
            if len(self.valuations) and self.valuations.n_states != n:
                raise ModelError(f"valuations cover {self.valuations.n_states} states, "
                                 f"expected {n}")
        if action_labels is not None:
            al = np.asarray(action_labels, dtype=object)
            if al.shape != (R,):
                raise ModelError(f"action labels have {al.size} entries, expected {R}")
            object.__setattr__(self, "action_labels", _readonly(al))

    # ----------------------------------------------------------------- sizes
    @property
    def n_states(self) -> int:
        return self.transitions.shape[1]

    @property
    def n_choices(self) -> int:
        return self.transitions.shape[0]

    @property
    def n_transitions(self) -> int:
        return int(self.transitions.nnz)

    @property
    def is_mdp(self) -> bool:
        return self.kind == "mdp"

    def __repr__(self) -> str:
        extra = f", {self.n_choices} choices" if self.is_mdp else ""
        return (f"{type(self).__name__}({self.n_states} states{extra}, "
                f"{self.n_transitions} transitions, "
                f"labels: {short_list(sorted(self.labels)) or 'none'}; "
                f"rewards: {short_list(sorted(self.rewards)) or 'none'})")

    def _repr_html_(self) -> str:
        """A small table for notebooks (sizes, initial states, labels with their state counts,
        rewards, variables); bounded in size whatever the model's size."""
        n_init = len(self.initial_states)
        rows: list[list] = [["states", self.n_states]]
        if self.is_mdp:
            rows.append(["choices", self.n_choices])
        rows += [["transitions", self.n_transitions],
                 ["initial states", short_list(self.initial_states[:MAX_ITEMS].tolist(),
                                               total=n_init)]]
        names = sorted(self.labels)
        lab = [f"{k} ({int(np.count_nonzero(self.labels[k]))})" for k in names[:MAX_ITEMS]]
        rows.append(["labels (states)", short_list(lab, total=len(names)) or "none"])
        rows.append(["rewards", short_list(sorted(self.rewards)) or "none"])
        if self.valuations is not None and len(self.valuations):
            rows.append(["variables", short_list(self.valuations.names)])
        if self.n_fixed_deadlocks:
            rows.append(["fixed deadlocks", self.n_fixed_deadlocks])
        return html_table(rows, caption=type(self).__name__)

    # ----------------------------------------------------------------- derived views
    def with_(self, **changes: Any) -> Model:
        """A copy with some fields replaced (labels, rewards, valuations ...), revalidated."""
        fields = {"transitions": self.transitions, "group_starts": self.group_starts,
                  "initial_states": self.initial_states, "labels": self.labels,
                  "rewards": self.rewards, "valuations": self.valuations,
                  "action_labels": self.action_labels, "row_tolerance": self.row_tolerance}
        fields.update(changes)
        cls = type(self)
        if cls is Dtmc:
            fields.pop("group_starts")
            fields.pop("action_labels")
        return cls(**fields)

    def submodel(self, states: npt.ArrayLike, *,
                 initial_states: npt.ArrayLike | None = None) -> Model:
        """The sub-model on a state subset (bool mask or indices).

        Transitions leaving the subset are dropped, so every kept row must stay inside the
        subset (otherwise it would no longer be stochastic: a :class:`ModelError` says which).
        """
        n = self.n_states
        keep = np.zeros(n, bool)
        keep[np.asarray(states) if np.asarray(states).dtype != np.bool_ else
             np.flatnonzero(states)] = True
        new_id = np.full(n, -1, np.int64)
        new_id[keep] = np.arange(int(keep.sum()))
        rows = keep[self.row_state]
        P = self.transitions[np.flatnonzero(rows)]
        leaving = ~keep[P.indices]
        if leaving.any():
            k = int(np.flatnonzero(leaving)[0])
            r = int(np.flatnonzero(rows)[np.searchsorted(P.indptr, k, side="right") - 1])
            s = int(self.row_state[r])
            raise ModelError(f"state {s} has a transition to state {int(P.indices[k])} outside "
                             f"the subset", state=s, row=r)
        P = sp.csr_matrix((P.data, new_id[P.indices], P.indptr), shape=(P.shape[0], keep.sum()))
        counts = np.diff(self.group_starts)[keep]
        gs = np.concatenate([[0], np.cumsum(counts)])
        if initial_states is None:
            init = self.initial_states[keep[self.initial_states]]
            initial_states = new_id[init]
        labels = {k: v[keep] for k, v in self.labels.items() if k != "init"}
        rewards = {k: RewardModel(None if r.state is None else r.state[keep],
                                  None if r.action is None else r.action[rows])
                   for k, r in self.rewards.items()}
        val = None if self.valuations is None else self.valuations.subset(keep)
        fields = {"transitions": P, "initial_states": initial_states, "labels": labels,
                  "rewards": rewards, "valuations": val, "row_tolerance": self.row_tolerance}
        if isinstance(self, Mdp):
            fields["group_starts"] = gs
            fields["action_labels"] = (None if self.action_labels is None
                                       else self.action_labels[rows])
        return type(self)(**fields)

    def to_networkx(self, *, max_states: int = 100_000) -> Any:
        """A ``networkx.MultiDiGraph`` for small models: nodes carry labels and valuations,
        edges carry ``prob`` and (MDPs) ``choice`` and ``action``."""
        import networkx as nx

        if self.n_states > max_states:
            raise ModelError(f"model has {self.n_states} states; to_networkx is meant for "
                             f"small models (max_states={max_states})")
        g = nx.MultiDiGraph()
        for s in range(self.n_states):
            attrs: dict[str, object] = {"labels": [k for k, m in self.labels.items() if m[s]]}
            if self.valuations is not None:
                attrs.update(self.valuations.row(s))
            g.add_node(s, **attrs)
        P = self.transitions.tocoo()
        rs = self.row_state
        gs = self.group_starts
        for r, t, p in zip(P.row.tolist(), P.col.tolist(), P.data.tolist()):
            s = int(rs[r])
            attrs = {"prob": p}
            if self.is_mdp:
                attrs["choice"] = r - int(gs[s])
                if self.action_labels is not None:
                    attrs["action"] = self.action_labels[r]
            g.add_edge(s, t, **attrs)
        return g


def _row_sums(data: np.ndarray, indptr: np.ndarray, nnz: np.ndarray) -> np.ndarray:
    """``np.add.reduceat(data, indptr[:-1])`` bit for bit, without reduceat's cost of about
    0.3 us per row (1.6 s on 5M rows; twice that with int32 ``indptr``).  numpy reduces a
    row of n <= 8 entries as ``a0 + (a1 + a2 + ... )``, summed left to right: done here for
    all rows at once, one pass per entry position; longer rows (and empty ones, which
    reduceat reads differently) go through reduceat itself.  ``nnz``: the row lengths."""
    start = indptr[:-1]
    if nnz.size and nnz.min() == 0:
        return np.add.reduceat(data, start.astype(np.int64))
    sums = data[start]
    rows = np.flatnonzero(nnz >= 2)
    if rows.size:
        first = start[rows]
        rest = data[first + 1]
        for t in range(2, 8):
            sel = np.flatnonzero(nnz[rows] > t)
            if not sel.size:
                break
            rest[sel] += data[first[sel] + t]
        sums[rows] += rest
        del rest, first
    long = np.flatnonzero(nnz > 8)
    if long.size:
        lo = start[long].astype(np.int64)
        hi = lo + nnz[long]
        last = hi[-1] == data.size           # reduceat's indices must be < data.size
        pairs = np.empty(2 * (long.size - last), np.int64)
        pairs[0::2], pairs[1::2] = lo[:long.size - last], hi[:long.size - last]
        if pairs.size:
            sums[long[:long.size - last]] = np.add.reduceat(data, pairs)[0::2]
        if last:
            sums[long[-1]] = np.add.reduceat(data, lo[-1:])[0]
    return sums


def _fix_deadlocks(P, gs, action_labels, empty_state):
    """Give each deadlock state one self-loop choice.  Returns the new P, gs, labels, count."""
    n = P.shape[1]
    counts = np.diff(gs)
    dead = np.flatnonzero(empty_state)
    if P.shape[0] == n and (counts == 1).all():
        # DTMC-shaped: fill the empty rows in place
        coo = P.tocoo()
        rows = np.concatenate([coo.row, dead])
        cols = np.concatenate([coo.col, dead])
        vals = np.concatenate([coo.data, np.ones(dead.size)])
        P = sp.csr_matrix((vals, (rows, cols)), shape=P.shape)
        return P, gs, action_labels, int(dead.size)
    # MDP: insert one row per empty group
    new_counts = counts.copy()
    new_counts[dead] = 1
    new_gs = np.concatenate([[0], np.cumsum(new_counts)])
    old_rows = np.repeat(np.arange(n), counts)
    old_pos = new_gs[old_rows] + (np.arange(P.shape[0]) - gs[old_rows])
    coo = P.tocoo()
    rows = np.concatenate([old_pos[coo.row], new_gs[dead]])
    cols = np.concatenate([coo.col, dead])
    vals = np.concatenate([coo.data, np.ones(dead.size)])
    P = sp.csr_matrix((vals, (rows, cols)), shape=(int(new_gs[-1]), n))
    if action_labels is not None:
        al = np.empty(int(new_gs[-1]), dtype=object)
        al[:] = None
        al[old_pos] = np.asarray(action_labels, dtype=object)
        action_labels = al
    return P, new_gs, action_labels, int(dead.size)


class Dtmc(Model):
    """A discrete-time Markov chain: ``transitions`` is an n x n row-stochastic CSR matrix.

    >>> import numpy as np, scipy.sparse as sp
    >>> m = Dtmc(sp.csr_matrix(np.array([[0.5, 0.5], [0.0, 1.0]])), initial_states=[0],
    ...          labels={"goal": np.array([False, True])})
    >>> m.n_states, m.n_transitions
    (2, 3)
    """

    kind = "dtmc"

    def __init__(self, transitions: sp.spmatrix | npt.ArrayLike, *,
                 initial_states: npt.ArrayLike,
                 labels: Mapping[str, npt.ArrayLike] | None = None,
                 rewards: Mapping[str, RewardModel | npt.ArrayLike] | None = None,
                 valuations: Valuations | None = None,
                 row_tolerance: float = DEFAULT_ROW_TOLERANCE, fix_deadlocks: bool = False,
                 group_starts: npt.ArrayLike | None = None,
                 action_labels: npt.ArrayLike | None = None) -> None:
        # (group_starts and action_labels are accepted for symmetry with Mdp and ignored)
        P: sp.spmatrix = transitions if sp.issparse(transitions) else sp.csr_matrix(
            np.asarray(transitions, float))
        if P.shape[0] != P.shape[1]:
            raise ModelError(f"a DTMC needs a square matrix, got {P.shape[0]}x{P.shape[1]}")
        n = P.shape[0]
        super().__init__(transitions=P, group_starts=np.arange(n + 1),
                         initial_states=np.asarray(initial_states), labels=_labels_in(labels),
                         rewards=_rewards_in(rewards), valuations=valuations,
                         action_labels=None, row_tolerance=row_tolerance,
                         fix_deadlocks=fix_deadlocks)

    @classmethod
    def from_arrays(cls, n_states: int, src: npt.ArrayLike, dst: npt.ArrayLike,
                    prob: npt.ArrayLike, **kw: Any) -> Dtmc:
        """Vectorised constructor from COO arrays (duplicates are summed)."""
        src = np.asarray(src, np.int64)
        dst = np.asarray(dst, np.int64)
        _check_index_range(src, n_states, "source")
        _check_index_range(dst, n_states, "target")
        P = sp.csr_matrix((np.asarray(prob, float), (src, dst)), shape=(n_states, n_states))
        return cls(P, **kw)


class Mdp(Model):
    """A Markov decision process: ``transitions`` is R x n (rows are choices), and
    ``group_starts`` gives the rows of each state.

    >>> import numpy as np, scipy.sparse as sp
    >>> P = sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]))
    >>> m = Mdp(P, group_starts=[0, 2, 3], initial_states=[0])
    >>> m.n_states, m.n_choices
    (2, 3)
    """

    kind = "mdp"

    def __init__(self, transitions: sp.spmatrix | npt.ArrayLike, *,
                 group_starts: npt.ArrayLike, initial_states: npt.ArrayLike,
                 labels: Mapping[str, npt.ArrayLike] | None = None,
                 rewards: Mapping[str, RewardModel | npt.ArrayLike] | None = None,
                 valuations: Valuations | None = None,
                 action_labels: npt.ArrayLike | None = None,
                 row_tolerance: float = DEFAULT_ROW_TOLERANCE,
                 fix_deadlocks: bool = False) -> None:
        super().__init__(transitions=transitions, group_starts=np.asarray(group_starts),
                         initial_states=np.asarray(initial_states), labels=_labels_in(labels),
                         rewards=_rewards_in(rewards), valuations=valuations,
                         action_labels=None if action_labels is None
                         else np.asarray(action_labels, dtype=object),
                         row_tolerance=row_tolerance, fix_deadlocks=fix_deadlocks)

    @classmethod
    def from_arrays(cls, n_states: int, row_state: npt.ArrayLike, row: npt.ArrayLike,
                    col: npt.ArrayLike, prob: npt.ArrayLike, **kw: Any) -> Mdp:
        """Vectorised constructor.

        ``row_state[r]`` is the state of choice r (non-decreasing); ``(row, col, prob)`` are
        the COO entries of the choice matrix.
        """
        row_state = np.asarray(row_state, np.int64)
        if row_state.size and (np.diff(row_state) < 0).any():
            r = int(np.flatnonzero(np.diff(row_state) < 0)[0]) + 1
            raise ModelError(f"choices must be sorted by state; row {r} breaks the order",
                             row=r)
        _check_index_range(row_state, n_states, "choice owner")
        _check_index_range(np.asarray(col, np.int64), n_states, "target")
        counts = np.bincount(row_state, minlength=n_states)
        gs = np.concatenate([[0], np.cumsum(counts)])
        P = sp.csr_matrix((np.asarray(prob, float), (np.asarray(row, np.int64),
                                                      np.asarray(col, np.int64))),
                          shape=(row_state.size, n_states))
        return cls(P, group_starts=gs, **kw)

    def induced_dtmc(self, scheduler: Scheduler | MemoryScheduler | npt.ArrayLike) -> Dtmc:
        """The DTMC obtained by playing a memoryless deterministic scheduler, or, for a
        :class:`~mcadas.models.scheduler.MemoryScheduler`, the chain on its memory states
        (labels, state rewards and valuations follow each memory state's model state)."""
        from .scheduler import MemoryScheduler, Scheduler

        if isinstance(scheduler, MemoryScheduler):
            st = scheduler.state
            labels = {k: np.asarray(v)[st] for k, v in self.labels.items()}
            rewards = {k: RewardModel(np.asarray(r.state)[st], None)
                       for k, r in self.rewards.items() if r.state is not None}
            val = self.valuations.subset(st) if self.valuations is not None else None
            return Dtmc(scheduler.chain, initial_states=scheduler.initial, labels=labels,
                        rewards=rewards, valuations=val, row_tolerance=self.row_tolerance)

        choice = scheduler.choices if isinstance(scheduler, Scheduler) else np.asarray(scheduler)
        choice = np.asarray(choice, np.int64)
        counts = np.diff(self.group_starts)
        if choice.shape != (self.n_states,):
            raise ModelError(f"scheduler has {choice.size} entries, expected {self.n_states}")
        bad = (choice < 0) | (choice >= counts)
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            raise ModelError(f"scheduler picks choice {int(choice[s])} at state {s}, which has "
                             f"{int(counts[s])} choices", state=s)
        rows = self.group_starts[:-1] + choice
        P = self.transitions[rows]
        rewards = {k: RewardModel(r.state, None if r.action is None else r.action[rows])
                   for k, r in self.rewards.items()}
        out = Dtmc(P, initial_states=self.initial_states,
                   labels={k: v for k, v in self.labels.items()}, rewards=rewards,
                   valuations=self.valuations, row_tolerance=self.row_tolerance)
        hint = self.__dict__.get(LAYER_HINT)
        if hint is not None:        # the chain's transitions are some of this model's
            object.__setattr__(out, LAYER_HINT, hint)
        return out


def _check_index_range(idx: np.ndarray, n: int, what: str):
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        bad = idx[(idx < 0) | (idx >= n)][0]
        raise ModelError(f"{what} index {int(bad)} out of range 0..{n - 1}")

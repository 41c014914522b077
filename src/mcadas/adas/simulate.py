"""Sampling runs of the human DTMC, or of the human + ADAS MDP under a policy.

All runs advance together, one model step at a time: every live run draws its successor at once
from the cumulative row probabilities (one :func:`numpy.searchsorted` over the whole matrix), until
it reaches an absorbing state (a probability-1 self-loop) or ``max_steps``.  The random stream is
a seeded :class:`numpy.random.Generator`, so the same seed gives the same runs.

>>> import numpy as np
>>> from mcadas.models.model import Dtmc
>>> # 0 -> 1 (crash, p=0.25) or 2 (home, p=0.75); both absorbing
>>> m = Dtmc.from_arrays(3, [0, 0, 1, 2], [1, 2, 1, 2], [0.25, 0.75, 1, 1],
...                      initial_states=[0], labels={"crash": [1], "end": [2]})
>>> runs = sample_runs(m, 10000, seed=1)
>>> runs.states.shape, int(runs.lengths.max())
((10000, 2), 1)
>>> bool(abs(runs.crashed.mean() - 0.25) < 0.02)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from ..models.model import Model

__all__ = ["Runs", "RunStats", "sample_runs", "pick_run"]


@dataclass(frozen=True)
class RunStats:
    """Outcome statistics of a batch of runs.

    ``crash_rate`` with its standard error ``crash_se``; ``end_rate``: fraction of runs that
    reach the end of the road; ``mean_time_to_end``: mean ``t`` (s) of the first state with
    ``x = length`` among those runs (``None`` if none does); ``mean_steps``: mean number of model
    steps until absorption; ``truncated``: runs stopped by ``max_steps``.
    """

    runs: int
    crashes: int
    crash_rate: float
    crash_se: float
    end_rate: float
    mean_time_to_end: float | None
    mean_steps: float
    truncated: int

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    def summary(self) -> str:
        t = "-" if self.mean_time_to_end is None else f"{self.mean_time_to_end:.2f} s"
        return (f"{self.runs} runs: crash rate {self.crash_rate:.4f} ± {self.crash_se:.4f}, "
                f"reached the end {self.end_rate:.1%}, mean time to the end {t}")


@dataclass(frozen=True, eq=False)
class Runs:
    """A batch of sampled runs.

    Attributes
    ----------
    states : int64 array (runs, steps + 1)
        State ids; after absorption a run repeats its absorbing state (padding).
    lengths : int64 array (runs,)
        Number of steps until the absorbing state was reached (``states[i, lengths[i]]`` is
        the final state).
    model
        The chain that was sampled (a DTMC; the induced one for an MDP and a policy).
    truncated : bool array (runs,)
        Runs stopped by ``max_steps`` before absorption.
    """

    states: np.ndarray
    lengths: np.ndarray
    model: Model
    truncated: np.ndarray

    @property
    def n_runs(self) -> int:
        return self.states.shape[0]

    def __repr__(self) -> str:
        steps = int(self.lengths.max()) if self.lengths.size else 0
        return (f"Runs({self.n_runs} runs of at most {steps} steps, "
                f"{int(self.truncated.sum())} truncated, on a {self.model.n_states}-state "
                f"chain)")

    @property
    def final_states(self) -> np.ndarray:
        return self.states[np.arange(self.n_runs), self.lengths]

    def values(self, name: str) -> np.ndarray:
        """Valuation ``name`` along every run, shape ``(runs, steps + 1)``."""
        val = self.model.valuations
        if val is None or name not in val:
            known = () if val is None else val.names
            raise UserError(f"unknown state variable {name!r}; the model has "
                            f"{', '.join(known) or 'no variables'}")
        return val[name][self.states]

    def label(self, name: str) -> np.ndarray:
        """Label ``name`` along every run, shape ``(runs, steps + 1)``."""
        return self.model.label(name)[self.states]

    def trajectory(self, i: int) -> dict[str, np.ndarray]:
        """Run ``i`` without padding: ``{"state": ids, var: values ...}``."""
        s = self.states[i, :self.lengths[i] + 1]
        out = {"state": s}
        if self.model.valuations is not None:
            for n in self.model.valuations.names:
                out[n] = self.model.valuations[n][s]
        return out

    @property
    def crashed(self) -> np.ndarray:
        """Per run: whether it crashed (label ``crash``, else variable ``crashed``)."""
        if "crash" in self.model.labels:
            return self.model.labels["crash"][self.final_states]
        return self.values("crashed")[np.arange(self.n_runs), self.lengths].astype(bool)

    def first_time(self, mask_name: str = "end") -> np.ndarray:
        """Per run: index of the first step in label ``mask_name`` (-1 if never)."""
        hit = self.label(mask_name)
        first = np.argmax(hit, axis=1)
        return np.where(hit.any(axis=1), first, -1)

    def stats(self) -> RunStats:
        n = self.n_runs
        crashed = self.crashed
        c = int(crashed.sum())
        rate = c / n if n else float("nan")
        se = float(np.sqrt(rate * (1 - rate) / n)) if n else float("nan")
        if "end" in self.model.labels:
            first = self.first_time("end")
            reached = first >= 0
        else:
            reached = np.zeros(n, bool)
            first = np.full(n, -1)
        mean_t = None
        if reached.any() and self.model.valuations is not None and "t" in self.model.valuations:
            t = self.model.valuations["t"][self.states[np.flatnonzero(reached), first[reached]]]
            mean_t = float(t.mean())
        return RunStats(runs=n, crashes=c, crash_rate=float(rate), crash_se=se,
                        end_rate=float(reached.mean()) if n else float("nan"),
                        mean_time_to_end=mean_t,
                        mean_steps=float(self.lengths.mean()) if n else float("nan"),
                        truncated=int(self.truncated.sum()))


def sample_runs(model, n_runs: int = 1000, *, policy=None, seed=None,
                max_steps: int = 100_000) -> Runs:
    """Sample ``n_runs`` runs from the initial state (vectorised over the runs).

    Parameters
    ----------
    model : Dtmc or Mdp
        An MDP needs ``policy``.
    n_runs : int
    policy : Policy, MemoryPolicy, Scheduler, MemoryScheduler or array of int, optional
        The policy resolving the MDP's choices (with memory: the runs follow its chain on
        the memory states, whose valuations are those of their model states).
    seed : int or numpy.random.Generator, optional
    max_steps : int
        Safety cap on the number of steps (the ADAS models absorb within ~80 steps).

    Returns
    -------
    Runs
    """
    if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
        raise UserError(f"the number of runs must be a positive integer, got {n_runs!r}")
    if model.is_mdp:
        if policy is None:
            raise UserError("an MDP needs a policy to be simulated (e.g. synthesize(...).policy)")
        from .policy import MemoryPolicy, Policy

        sched = policy.scheduler if isinstance(policy, (Policy, MemoryPolicy)) else policy
        chain = model.induced_dtmc(sched)
    else:
        chain = model
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    P = chain.transitions
    n = P.shape[0]
    nnz_row = np.diff(P.indptr)
    row_of = np.repeat(np.arange(n), nnz_row)
    # cumulative probabilities shifted by the row index: row r occupies (r, r + 1]
    cum = np.empty(P.nnz)
    cs = np.cumsum(P.data)
    starts = P.indptr[:-1]
    before = np.concatenate([[0.0], cs])[starts]
    cum[:] = cs - np.repeat(before, nnz_row) + row_of
    absorbing = (nnz_row == 1) & (P.indices[np.minimum(starts, max(P.nnz - 1, 0))]
                                  == np.arange(n))
    init = chain.initial_states
    cur = init[rng.integers(init.size, size=n_runs)] if init.size > 1 \
        else np.full(n_runs, init[0], np.int64)
    cols = [cur.copy()]
    lengths = np.zeros(n_runs, np.int64)
    live = np.flatnonzero(~absorbing[cur])
    step = 0
    while live.size and step < max_steps:
        s = cur[live]
        u = rng.random(live.size)
        k = np.searchsorted(cum, s + u, side="right")
        k = np.clip(k, starts[s], P.indptr[s + 1] - 1)   # rounding at the row end
        cur = cur.copy()
        cur[live] = P.indices[k]
        step += 1
        lengths[live] = step
        cols.append(cur)
        live = live[~absorbing[cur[live]]]
    truncated = np.zeros(n_runs, bool)
    truncated[live] = True
    return Runs(np.stack(cols, axis=1), lengths, chain, truncated)


def pick_run(runs: Runs, *, crashed: bool | None = None) -> int:
    """Index of the first run with the given outcome (``crashed=None``: the first run).

    Falls back to run 0 if no run has that outcome.
    """
    if crashed is None:
        return 0
    hit = np.flatnonzero(runs.crashed == bool(crashed))
    return int(hit[0]) if hit.size else 0

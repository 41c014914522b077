"""Schedulers (policies) as plain integer arrays of local choice indices."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Scheduler:
    """A memoryless deterministic scheduler: ``choices[s]`` is the local choice index of state
    s, so the row played is ``group_starts[s] + choices[s]``.  Completed on every state."""

    choices: np.ndarray

    def rows(self, group_starts: np.ndarray) -> np.ndarray:
        return np.asarray(group_starts)[:-1] + self.choices

    def choice(self, state: int, steps_taken: int = 0) -> int:
        return int(self.choices[state])

    def to_json(self) -> dict:
        return {"kind": "memoryless", "choices": self.choices.tolist()}


@dataclass(frozen=True)
class StepScheduler:
    """A step-dependent deterministic scheduler for bounded properties (``F<=k`` ...).

    ``first`` is the decision with ``bound`` steps left (played at step 0).  ``changes[j]``
    holds the sparse difference ``(states, choices)`` of the decision with ``bound-j`` steps
    left against the one with ``bound-j+1`` steps left, for j = 1..bound-1.  After ``bound``
    steps the choice is irrelevant and ``after`` (the first decision) is played.
    """

    bound: int
    first: np.ndarray
    changes: tuple = field(default_factory=tuple)

    def decisions(self):
        """Yield the full choice vector for steps_taken = 0, 1, ..., bound-1."""
        cur = self.first.copy()
        yield cur.copy()
        for states, choices in self.changes:
            cur[states] = choices
            yield cur.copy()

    def choice(self, state: int, steps_taken: int = 0) -> int:
        c = int(self.first[state])
        for j, (states, choices) in enumerate(self.changes, start=1):
            if j > steps_taken:
                break
            hit = np.flatnonzero(states == state)
            if hit.size:
                c = int(choices[hit[0]])
        return c

    def at_step(self, steps_taken: int) -> Scheduler:
        cur = self.first.copy()
        for j, (states, choices) in enumerate(self.changes, start=1):
            if j > steps_taken:
                break
            cur[states] = choices
        return Scheduler(cur)

    @property
    def stationary_from(self) -> int:
        """The step from which the decision never changes any more."""
        last = 0
        for j, (states, _) in enumerate(self.changes, start=1):
            if len(states):
                last = j
        return last

    def to_json(self) -> dict:
        return {"kind": "step-dependent", "bound": self.bound, "first": self.first.tolist(),
                "changes": [{"step": j, "states": s.tolist(), "choices": c.tolist()}
                            for j, (s, c) in enumerate(self.changes, start=1)]}

"""The three lookup tables of the driver abstraction (SPEC.md section 3) as dense arrays.

Index conventions (all 0-based arrays, physical values in the docstrings):

* :class:`ControlTable` arrays have shape ``(2, G, 43, 20, 20)`` indexed
  ``[o_lane-1, gain_set, d-1, vi1-15, vi2-15]``; ``G`` is 1 for the human table and 3 for the
  ADAS table (gain sets C1, C2, C3 in that order; C1 is the human's own steering law).
* :class:`AccTable` ``a`` has shape ``(80, 20)`` indexed ``[d-1, v-15]``.
* :class:`DmTable` ``lane1`` has shape ``(3, 80, 20)`` indexed ``[type-1, d-1, v-15]`` and
  ``lane2`` has shape ``(3, 80)`` indexed ``[type-1, d-1]``; values are P_lC (2 decimals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

V_MIN, V_MAX = 15, 34
N_V = V_MAX - V_MIN + 1
D_LC_MAX = 43   # lane-change table gap cap
D_MAX = 80      # acc / dm table gap cap
HUMAN_GAINS = ((15.0, 3.0, 5.0),)
ADAS_GAINS = ((15.0, 3.0, 5.0), (17.0, 3.0, 6.0), (14.5, 3.0, 7.0))
DRIVERS = {"aggressive": 1, "average": 2, "cautious": 3}


@dataclass(frozen=True, eq=False)
class ControlTable:
    """Lane-change outcomes: collision probability, displacement, end speed, duration."""

    crash: np.ndarray   # float, Acc?
    dx: np.ndarray      # int, delta_x1 (biased by -d for o_lane 2, as in the original)
    vf: np.ndarray      # int, vf1
    dt: np.ndarray      # int, delta_t (s)
    gains: tuple = HUMAN_GAINS
    runs: int = 100
    #: delta_x2 column (lead car displacement, unused by the models; kept for round trips)
    dx2: np.ndarray | None = None

    @property
    def n_gains(self) -> int:
        return self.crash.shape[1]

    def human(self) -> "ControlTable":
        """The C1 rows only (the human's own steering law)."""
        if self.n_gains == 1:
            return self
        return ControlTable(self.crash[:, :1], self.dx[:, :1], self.vf[:, :1], self.dt[:, :1],
                            self.gains[:1], self.runs,
                            None if self.dx2 is None else self.dx2[:, :1])

    def index(self, lane, d, vi1, vi2):
        """Array index tuple (without the gain axis) for physical keys; d is capped at 43."""
        d = np.minimum(np.asarray(d), D_LC_MAX)
        return (np.asarray(lane) - 1, d - 1, np.asarray(vi1) - V_MIN, np.asarray(vi2) - V_MIN)


@dataclass(frozen=True, eq=False)
class AccTable:
    """The human's acceleration choice a in {-2..3} by gap d (1..80) and speed v (15..34)."""

    a: np.ndarray

    def lookup(self, d, v):
        d = np.minimum(np.asarray(d), D_MAX)
        return self.a[d - 1, np.asarray(v) - V_MIN]


@dataclass(frozen=True, eq=False)
class DmTable:
    """Probability P_lC of deciding to change lane."""

    lane1: np.ndarray
    lane2: np.ndarray

    def p_lane1(self, driver: int, d, v):
        d = np.minimum(np.asarray(d), D_MAX)
        return self.lane1[driver - 1, d - 1, np.asarray(v) - V_MIN]

    def p_lane2(self, driver: int, d):
        d = np.minimum(np.asarray(d), D_MAX)
        return self.lane2[driver - 1, d - 1]


@dataclass(frozen=True, eq=False)
class Tables:
    control: ControlTable
    acc: AccTable
    dm: DmTable
    source: str = "mcadas"

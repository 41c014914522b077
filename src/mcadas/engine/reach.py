"""Compatibility module: the formula-free entry points used to live here.

They are now split by topic -- :mod:`.probabilities`, :mod:`.rewards`, :mod:`.longrun`,
:mod:`.conditional` -- with solver dispatch in :mod:`.dispatch` and scheduler extraction in
:mod:`.schedulers`.  Import them from :mod:`mcadas.engine`.
"""

from __future__ import annotations

from .conditional import conditional_reachability, expected_terminal_values
from .dispatch import POLICY_ITERATION_LIMIT, solve_system
from .longrun import long_run_rewards, steady_state_probabilities
from .probabilities import (bounded_until_probabilities, next_probabilities,
                            reachability_probabilities, reachability_probabilities_many,
                            until_probabilities)
from .rewards import (cumulative_rewards, instantaneous_rewards, reachability_rewards,
                      row_rewards, total_rewards)

__all__ = ["until_probabilities", "reachability_probabilities", "next_probabilities",
           "bounded_until_probabilities", "reachability_rewards", "cumulative_rewards",
           "instantaneous_rewards", "total_rewards", "steady_state_probabilities",
           "long_run_rewards", "row_rewards", "solve_system", "conditional_reachability",
           "expected_terminal_values", "reachability_probabilities_many",
           "POLICY_ITERATION_LIMIT"]

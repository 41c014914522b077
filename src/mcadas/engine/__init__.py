"""Numerics without formulas: graph precomputation, the Bellman operator, solvers and
formula-free entry points that take numpy masks.

>>> import numpy as np
>>> from mcadas.models import ModelBuilder
>>> b = ModelBuilder("dtmc")
>>> for s, t, p in [(0, 0, .5), (0, 1, .5), (1, 1, 1)]:
...     b.add_transition(s, t, p)
>>> m = b.build()
>>> float(reachability_probabilities(m, np.array([False, True])).values[0])
1.0
"""

from .env import DEFAULT_ENV, METHODS, NumericResult, SolverEnv
from .reach import (bounded_until_probabilities, conditional_reachability,
                    expected_terminal_values, cumulative_rewards, instantaneous_rewards,
                    long_run_rewards, next_probabilities, reachability_probabilities,
                    reachability_probabilities_many,
                    reachability_rewards, row_rewards, steady_state_probabilities,
                    total_rewards, until_probabilities)

__all__ = ["DEFAULT_ENV", "METHODS", "NumericResult", "SolverEnv",
           "bounded_until_probabilities", "conditional_reachability",
           "expected_terminal_values", "cumulative_rewards", "instantaneous_rewards",
           "long_run_rewards", "next_probabilities", "reachability_probabilities", "reachability_probabilities_many",
           "reachability_rewards", "row_rewards", "steady_state_probabilities",
           "total_rewards", "until_probabilities"]

"""Elimination by Russian roulette (docs/pmc.md, "Elimination").

After every inner step, alive member i continues with probability c_i and, if it continues, its quantum
multiplier is scaled by (1 - q) / c_i, so E[multiplier x alive | state] = (1 - q) x multiplier whatever
c_i is: the expected deposits of the state-independent schedule (continue with 1 - q, M = K / q mutations
per chain on average) are kept, and a member's state may change only the variance. q is the stop fraction
(the option ``eliminate``), the rule the option ``elimination``.

* ``"schedule"``: c_i = 1 - q for every member (the default: measured better at equal time, see
  benchmarks/RESULTS.md).
* ``"acceptance"``: members that accepted more in this step (well explored) get a lower c_i,
  c_i = clip((1 - q) (1.5 - acc_i) / mean, min_continue, max_continue). max_continue < 1: no member is
  immortal — a member that accepts nothing still stops with probability >= 1 - max_continue per step.
"""
from __future__ import annotations

import numpy as np


def continue_probabilities(rule: str, stop_fraction: float, acceptance: np.ndarray, min_continue: float = 0.1,
                           max_continue: float = 0.95) -> np.ndarray:
    """c_i per member for the rule, with q = ``stop_fraction``."""
    if rule == "schedule":
        return np.full(acceptance.shape, 1.0 - stop_fraction)
    if rule == "acceptance":
        score = 1.5 - acceptance
        mean = score.mean() if score.size else 1.0
        return np.clip((1.0 - stop_fraction) * score / mean, min_continue, max_continue)
    raise ValueError(f"unknown elimination rule {rule!r}")


def roulette(rule: str, stop_fraction: float, acceptance: np.ndarray, multiplier: np.ndarray, u: np.ndarray,
             min_continue: float = 0.1, max_continue: float = 0.95):
    """One roulette over alive members: returns (continue mask, new multipliers). ``u`` are uniform
    random numbers, one per member; q = ``stop_fraction``."""
    c = continue_probabilities(rule, stop_fraction, acceptance, min_continue, max_continue)
    cont = u < c
    m = multiplier.astype(np.float64).copy()
    m[cont] *= (1.0 - stop_fraction) / c[cont]
    return cont, m

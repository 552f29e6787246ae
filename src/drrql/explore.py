"""Action selection over a row of Q values restricted to an *allowed* set (bit a set = allowed).

- Soft-Max (paper Eq. 4) and Safe Soft-Max (Eq. 6, the same over the non-vetoed actions only),
  computed stably as exp((Q − max Q) / τ), so any τ > 0 is safe;
- ε-greedy (paper, Experiment 2): with probability ε a uniform allowed action, else greedy;
- greedy with ties to the lowest action (evaluations, [code]) or at random.

Schedules (docs/spec.md §2.4): τ_e = max(τ0 − τ0·e/n_e, τ_min) and ε_e = max(ε0 − ε0·e/n_e, ε_min) before
episode e (0-based): τ0 = 10 falls by 10/n_e per episode; ε0 = 1 by 1/n_e.
"""

from __future__ import annotations

import numpy as np
from numba import njit

SOFTMAX, EPSILON_GREEDY = 0, 1
EXPLORATION_NAMES = ("softmax", "epsilon")


@njit(cache=True, inline="always")
def max_allowed(q, allowed) -> float:
    """max over allowed actions of q (allowed must be non-empty)."""
    best = -np.inf
    for a in range(q.shape[0]):
        if allowed >> a & 1 and q[a] > best:
            best = q[a]
    return best


#: ``lowest_ties`` of the greedy evaluations (ties to the lowest action), as a numpy bool: numba
#: compiles a callee once more for a literal ``True``, and training passes the config's flag.
LOWEST_TIES = np.bool_(True)


@njit(cache=True)
def greedy(q, allowed, rng, lowest_ties) -> int:
    """argmax over allowed actions; ties to the lowest index, or uniformly at random."""
    best = max_allowed(q, allowed)
    if lowest_ties:
        for a in range(q.shape[0]):
            if allowed >> a & 1 and q[a] == best:
                return a
    n_best = 0
    for a in range(q.shape[0]):
        if allowed >> a & 1 and q[a] == best:
            n_best += 1
    pick = rng.integers(0, n_best)
    for a in range(q.shape[0]):
        if allowed >> a & 1 and q[a] == best:
            if pick == 0:
                return a
            pick -= 1
    return -1  # unreachable: allowed is never empty


@njit(cache=True, inline="always")
def is_greedy(q, allowed, a) -> bool:
    """Whether a is one of the allowed maximizers (Watkins' traces are cut otherwise)."""
    return q[a] == max_allowed(q, allowed)


@njit(cache=True)
def uniform_allowed(allowed, rng) -> int:
    """A uniformly random allowed action."""
    count = 0
    for a in range(5):
        count += allowed >> a & 1
    pick = rng.integers(0, count)
    for a in range(5):
        if allowed >> a & 1:
            if pick == 0:
                return a
            pick -= 1
    return -1


@njit(cache=True)
def softmax(q, allowed, tau, rng) -> int:
    """Sample a with probability ∝ exp((q_a − max q) / τ) among the allowed actions.

    Two passes over the five weights (the second recomputes them) instead of a temporary array:
    an allocation per move costs more than five exponentials.
    """
    top = max_allowed(q, allowed)
    total = 0.0
    for a in range(q.shape[0]):
        if allowed >> a & 1:
            total += np.exp((q[a] - top) / tau)
    u = rng.random() * total
    last = 0
    for a in range(q.shape[0]):
        if allowed >> a & 1:
            last = a
            u -= np.exp((q[a] - top) / tau)
            if u < 0.0:
                return a
    return last  # rounding: u landed on the total


@njit(cache=True)
def epsilon_greedy(q, allowed, eps, rng, lowest_ties) -> int:
    """With probability ε a uniform allowed action, else greedy."""
    if rng.random() < eps:
        return uniform_allowed(allowed, rng)
    return greedy(q, allowed, rng, lowest_ties)


@njit(cache=True)
def select(q, allowed, exploration, temperature, rng, lowest_ties) -> int:
    """The training-time choice: Soft-Max at τ = ``temperature`` or ε-greedy at ε = ``temperature``."""
    if exploration == SOFTMAX:
        return softmax(q, allowed, temperature, rng)
    return epsilon_greedy(q, allowed, temperature, rng, lowest_ties)


@njit(cache=True)
def schedule(start: float, floor: float, episode: int, n_episodes: int) -> float:
    """Linear decay by start/n_episodes per episode, floored: the value used in ``episode``."""
    return max(start - start * episode / n_episodes, floor)


# Kernels compiled without numba's reference counting (``_nrt=False``) draw through these: numba
# compiles a callee with its caller's flags unless the callee sets them, and the generator's
# draws allocate.


@njit(cache=True, _nrt=True)
def select_refcounted(q, allowed, exploration, temperature, rng, lowest_ties) -> int:
    """:func:`select`, compiled with reference counting."""
    return select(q, allowed, exploration, temperature, rng, lowest_ties)


@njit(cache=True, _nrt=True)
def integer_refcounted(rng, high) -> int:
    """A uniform integer in 0 … high − 1, compiled with reference counting."""
    return rng.integers(0, high)

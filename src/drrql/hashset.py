"""A power-of-two open-addressing table of int64 keys (linear probing, Fibonacci hashing), grown
by doubling inside a kernel: the visited sets of :mod:`drrql.search` and :mod:`drrql.limits`.
Callers keep its load at most 1/2 and keep the values in a parallel array."""

from __future__ import annotations

import numpy as np
from numba import njit

EMPTY = np.int64(-1)  # key of a free slot
_FIBONACCI = np.uint64(11400714819323198485)  # 2^64 / golden ratio


@njit(cache=True, inline="always")
def slot_of(keys, key):
    """The slot holding ``key``, or the free slot where it would go."""
    mask = keys.shape[0] - 1
    h = np.uint64(key) * _FIBONACCI
    h ^= h >> np.uint64(32)
    slot = np.int64(h & np.uint64(mask))
    while keys[slot] != key and keys[slot] != EMPTY:
        slot = (slot + 1) & mask
    return slot


@njit(cache=True)
def grown(keys, vals):
    """The table (``keys`` and its parallel ``vals``) rehashed into twice as many slots."""
    new_keys = np.full(2 * keys.shape[0], EMPTY, dtype=np.int64)
    new_vals = np.empty(2 * keys.shape[0], dtype=vals.dtype)
    for s in range(keys.shape[0]):
        if keys[s] != EMPTY:
            t = slot_of(new_keys, keys[s])
            new_keys[t] = keys[s]
            new_vals[t] = vals[s]
    return new_keys, new_vals

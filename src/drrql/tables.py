"""Sparse tables keyed by state codes: open addressing in the kernel, rows allocated on first visit.

A :class:`SparseTable` maps int64 keys (state codes) to dense row numbers, separately for each of
its ``owners`` (one per robot for the distributed learners, one for a centralized one), and holds
named *payload* arrays of shape (owners, rows, …) — Q values, cached flags, the learned model.
Memory therefore grows with the states actually visited, never with the 49^N state space.

The kernel functions take the raw arrays (``keys``, ``rowmap``, ``size``): numba reference-counts
every array of a tuple at each call, so the hot loops get arrays, not a table object.

Index: a power-of-two number of slots per owner, Fibonacci hashing, linear probing; the load is
kept below one half. A table grows (doubling, rehashed) only between episodes, by
:meth:`SparseTable.reserve`, so the kernel never reallocates.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numba import njit

EMPTY = -1
_FIBONACCI = np.uint64(11400714819323198485)  # 2^64 / golden ratio


@njit(cache=True, inline="always")
def _home_slot(key, mask):
    return np.int64((np.uint64(key) * _FIBONACCI) >> np.uint64(32)) & mask


@njit(cache=True)
def find_row(keys, rowmap, owner, key) -> int:
    """The row of ``key`` in ``owner``'s table, or −1 when it was never inserted."""
    mask = keys.shape[1] - 1
    slot = _home_slot(key, mask)
    while True:
        k = keys[owner, slot]
        if k == key:
            return rowmap[owner, slot]
        if k == EMPTY:
            return -1
        slot = (slot + 1) & mask


@njit(cache=True)
def find_or_insert(keys, rowmap, size, owner, key):
    """(row, inserted): the row of ``key``, a fresh one when it is new. Needs free capacity."""
    mask = keys.shape[1] - 1
    slot = _home_slot(key, mask)
    while True:
        k = keys[owner, slot]
        if k == key:
            return rowmap[owner, slot], False
        if k == EMPTY:
            row = size[owner]
            keys[owner, slot] = key
            rowmap[owner, slot] = row
            size[owner] = row + 1
            return row, True
        slot = (slot + 1) & mask


@njit(cache=True)
def _rehash(old_keys, old_rowmap, new_keys, new_rowmap):
    for owner in range(old_keys.shape[0]):
        mask = new_keys.shape[1] - 1
        for s in range(old_keys.shape[1]):
            key = old_keys[owner, s]
            if key == EMPTY:
                continue
            slot = _home_slot(key, mask)
            while new_keys[owner, slot] != EMPTY:
                slot = (slot + 1) & mask
            new_keys[owner, slot] = key
            new_rowmap[owner, slot] = old_rowmap[owner, s]


class SparseTable:
    """Per-owner hash index of state codes plus payload arrays of shape (owners, rows, …).

    ``payload_specs`` maps a payload name to (trailing shape, dtype, fill value of new rows).
    """

    FORMAT_VERSION = 1

    def __init__(
        self,
        owners: int,
        payload_specs: Mapping[str, tuple[tuple[int, ...], str, float]],
        rows: int = 1024,
    ) -> None:
        if owners < 1:
            raise ValueError(f"owners: {owners} is not allowed; must be ≥ 1")
        self.owners = owners
        self.specs = {
            name: (tuple(shape), np.dtype(dt), fill)
            for name, (shape, dt, fill) in payload_specs.items()
        }
        rows = max(16, int(rows))
        slots = 1 << int(np.ceil(np.log2(2 * rows)))
        self.keys = np.full((owners, slots), EMPTY, dtype=np.int64)
        self.rowmap = np.full((owners, slots), EMPTY, dtype=np.int64)
        self.size = np.zeros(owners, dtype=np.int64)
        self.payload = {
            name: np.full((owners, rows, *shape), fill, dtype=dt)
            for name, (shape, dt, fill) in self.specs.items()
        }

    @property
    def row_capacity(self) -> int:
        """Rows each owner can hold before the payload arrays must grow."""
        return (
            next(iter(self.payload.values())).shape[1] if self.payload else self.keys.shape[1] // 2
        )

    def __getitem__(self, name: str) -> np.ndarray:
        return self.payload[name]

    def reserve(self, headroom: int) -> bool:
        """Grow so that every owner can take ``headroom`` more rows at a load of at most one half.

        Returns whether anything was reallocated (callers must then re-fetch the arrays).
        """
        need = int(self.size.max()) + int(headroom)
        grew = False
        if need > self.row_capacity:
            rows = max(need, 2 * self.row_capacity)
            for name, (shape, dt, fill) in self.specs.items():
                old = self.payload[name]
                new = np.full((self.owners, rows, *shape), fill, dtype=dt)
                new[:, : old.shape[1]] = old
                self.payload[name] = new
            grew = True
        if 2 * need > self.keys.shape[1]:
            slots = 1 << int(np.ceil(np.log2(4 * need)))
            keys = np.full((self.owners, slots), EMPTY, dtype=np.int64)
            rowmap = np.full((self.owners, slots), EMPTY, dtype=np.int64)
            _rehash(self.keys, self.rowmap, keys, rowmap)
            self.keys, self.rowmap = keys, rowmap
            grew = True
        return grew

    def row(self, owner: int, key: int) -> int:
        """The row of ``key`` for ``owner`` (−1 when absent)."""
        return int(find_row(self.keys, self.rowmap, owner, np.int64(key)))

    def visited_keys(self, owner: int) -> np.ndarray:
        """The keys of ``owner``'s rows, in row order."""
        used = self.keys[owner] != EMPTY
        out = np.empty(int(self.size[owner]), dtype=np.int64)
        out[self.rowmap[owner, used]] = self.keys[owner, used]
        return out

    def nbytes(self) -> int:
        """Bytes held by the index and payload arrays (allocated capacity included)."""
        return int(
            self.keys.nbytes
            + self.rowmap.nbytes
            + self.size.nbytes
            + sum(a.nbytes for a in self.payload.values())
        )

    def owner_arrays(self, owner: int, prefix: str = "") -> dict[str, np.ndarray]:
        """One owner's part (keys in row order and its used payload rows), for saving it alone."""
        n = int(self.size[owner])
        out = {f"{prefix}keys": self.visited_keys(owner)}
        for name, arr in self.payload.items():
            out[f"{prefix}{name}"] = arr[owner, :n]
        return out

    def load_owner(self, owner: int, arrays: Mapping[str, np.ndarray], prefix: str = "") -> None:
        """Replace ``owner``'s contents by arrays saved with :meth:`owner_arrays`."""
        keys = np.asarray(arrays[f"{prefix}keys"], dtype=np.int64)
        self.reserve(max(0, len(keys) - int(self.size[owner])))
        self.keys[owner] = EMPTY
        self.rowmap[owner] = EMPTY
        self.size[owner] = 0
        for name, (_, _, fill) in self.specs.items():
            self.payload[name][owner] = fill
        for row, key in enumerate(keys):
            got, inserted = find_or_insert(self.keys, self.rowmap, self.size, owner, np.int64(key))
            if not inserted or got != row:
                raise ValueError(f"{prefix}keys: duplicate state code {key}")
        for name in self.specs:
            data = np.asarray(arrays[f"{prefix}{name}"])
            if data.shape[1:] != self.payload[name].shape[2:] or len(data) != len(keys):
                raise ValueError(f"{prefix}{name}: shape {data.shape} does not match the table")
            self.payload[name][owner, : len(keys)] = data

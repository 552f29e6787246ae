"""Tables keyed by state codes: a per-owner index of codes to rows, rows allocated on first visit.

Two tables share one kernel interface (``keys``, ``rowmap``, ``size`` and payload arrays of shape
(owners, rows, …), passed to :func:`find_row` and :func:`find_or_insert`):

* :class:`SparseTable` — open addressing (a power-of-two number of slots per owner, Fibonacci
  hashing, linear probing, load below one half) and one array per payload field; memory grows
  with the states visited, never with the 49^N state space.
* :class:`RowTable` — the learners' table: each row is one interleaved record (Q, flags, model …
  side by side, so that a move touches one or two cache lines; the payload arrays are strided
  views of it), and the index is *direct* — a dense int32 array of row + 1 per possible key
  (0: not visited) — whenever the key space fits :data:`DIRECT_INDEX_BUDGET`, else the open
  addressing of SparseTable. Every reachable non-terminal configuration has each offset inside
  the disc of radius L, so the state code is a perfect index of D^N entries (49^4 = 5.8 M on the
  paper's task, 23 MB per robot). The index and the rows are reserved as address space up front
  and committed by the operating system only as they are touched: rows are filled with their
  initial values just ahead of use, by :meth:`RowTable.reserve`.

A direct index travels as ``keys`` with an empty ``rowmap`` (shape (owners, 0)); the two kernel
functions tell the kinds apart by that shape, so every caller works with either table.

Tables grow only between episodes (:meth:`reserve`), so the kernels never reallocate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

EMPTY = -1
_FIBONACCI = np.uint64(11400714819323198485)  # 2^64 / golden ratio
#: Largest direct index (int32 per possible key, all owners together); beyond it, hashing.
DIRECT_INDEX_BUDGET = 512 * 2**20
#: Address space a RowTable reserves for its rows up front (committed only when filled); a
#: table that outgrows it is copied into a larger one, as a SparseTable is.
ROW_RESERVE_BYTES = 4 * 2**30


@intrinsic
def _prefetch2(typingctx, arr, i, j):
    """Hint the CPU to fetch ``arr[i, j]`` (2-D array) into the cache; no effect on results."""
    if not isinstance(arr, types.Array) or arr.ndim != 2:
        return None
    sig = types.void(arr, i, j)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        idx = [
            context.cast(builder, args[1], signature.args[1], types.intp),
            context.cast(builder, args[2], signature.args[2], types.intp),
        ]
        ptr = cgutils.get_item_pointer(
            context, builder, aryty, ary, idx, wraparound=False, boundscheck=False
        )
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p], fnty)
        # read, high temporal locality, data cache
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _prefetch3(typingctx, arr, i, j, byte_offset):
    """Hint the CPU to fetch the cache line ``byte_offset`` bytes past ``arr[i, j, 0]`` (3-D
    array; the address need not be inside the array: a prefetch never faults)."""
    if not isinstance(arr, types.Array) or arr.ndim != 3:
        return None
    sig = types.void(arr, i, j, byte_offset)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        idx = [
            context.cast(builder, args[1], signature.args[1], types.intp),
            context.cast(builder, args[2], signature.args[2], types.intp),
            context.get_constant(types.intp, 0),
        ]
        ptr = cgutils.get_item_pointer(
            context, builder, aryty, ary, idx, wraparound=False, boundscheck=False
        )
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        off = context.cast(builder, args[3], signature.args[3], types.intp)
        target = builder.gep(builder.bitcast(ptr, i8p), [off])
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p], fnty)
        builder.call(fn, [target, i32(1), i32(3), i32(1)])  # for writing, keep, data
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, inline="always")
def prefetch_row(first, owner, row, nbytes) -> None:
    """Start loading the ``nbytes`` of a row whose first field is the 3-D payload ``first``
    (a RowTable row: every cache line it touches). No effect on results."""
    for off in range(0, nbytes + 63, 64):
        _prefetch3(first, owner, row, min(off, nbytes - 1))


@njit(cache=True, inline="always")
def _home_slot(key, mask):
    return np.int64((np.uint64(key) * _FIBONACCI) >> np.uint64(32)) & mask


@njit(cache=True, inline="always")
def is_direct(rowmap) -> bool:
    """Whether an index is direct (``keys`` holds row + 1 per key) rather than hashed."""
    return rowmap.shape[1] == 0


@njit(cache=True, inline="always")
def prefetch_key(keys, rowmap, owner, key) -> None:
    """Start loading the index entry of ``key`` (no effect on results; a hint to the CPU)."""
    if is_direct(rowmap):
        if 0 <= key < keys.shape[1]:
            _prefetch2(keys, owner, key)
    else:
        _prefetch2(keys, owner, _home_slot(key, keys.shape[1] - 1))


@njit(cache=True, inline="always")
def find_row(keys, rowmap, owner, key) -> int:
    """The row of ``key`` in ``owner``'s table, or −1 when it was never inserted."""
    if is_direct(rowmap):
        if key < 0 or key >= keys.shape[1]:
            return -1
        return int(keys[owner, key]) - 1
    mask = keys.shape[1] - 1
    slot = _home_slot(key, mask)
    while True:
        k = keys[owner, slot]
        if k == key:
            return rowmap[owner, slot]
        if k == EMPTY:
            return -1
        slot = (slot + 1) & mask


@njit(cache=True, inline="always")
def find_or_insert(keys, rowmap, size, owner, key):
    """(row, inserted): the row of ``key``, a fresh one when it is new. Needs free capacity."""
    if is_direct(rowmap):
        if key < 0 or key >= keys.shape[1]:
            raise IndexError("state code outside the direct index")
        r = np.int64(keys[owner, key])
        if r != 0:
            return r - 1, False
        row = size[owner]
        keys[owner, key] = row + 1
        size[owner] = row + 1
        return row, True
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


def _rehashed(keys: np.ndarray, rowmap: np.ndarray, need: int) -> tuple[np.ndarray, np.ndarray]:
    """A hash index of the next power of two ≥ 4 · ``need`` slots per owner (load below one half
    for ``need`` keys) holding every entry of (``keys``, ``rowmap``)."""
    slots = 1 << int(np.ceil(np.log2(4 * need)))
    new_keys = np.full((keys.shape[0], slots), EMPTY, dtype=np.int64)
    new_rowmap = np.full((keys.shape[0], slots), EMPTY, dtype=np.int64)
    _rehash(keys, rowmap, new_keys, new_rowmap)
    return new_keys, new_rowmap


@njit(cache=True)
def insert_in_order(keys, rowmap, size, owner, codes) -> int:
    """Insert ``codes`` into ``owner``'s empty index as rows 0, 1, …; returns the position of
    the first duplicate, or −1 when there is none."""
    for row in range(codes.shape[0]):
        got, inserted = find_or_insert(keys, rowmap, size, owner, codes[row])
        if not inserted or got != row:
            return row
    return -1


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
            self.keys, self.rowmap = _rehashed(self.keys, self.rowmap, need)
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
        dup = insert_in_order(self.keys, self.rowmap, self.size, owner, keys)
        if dup >= 0:
            raise ValueError(f"{prefix}keys: duplicate state code {keys[dup]}")
        for name in self.specs:
            data = np.asarray(arrays[f"{prefix}{name}"])
            if data.shape[1:] != self.payload[name].shape[2:] or len(data) != len(keys):
                raise ValueError(f"{prefix}{name}: shape {data.shape} does not match the table")
            self.payload[name][owner, : len(keys)] = data


class RowTable:
    """Per-owner index of state codes (direct or hashed, see the module docstring) and rows of
    one interleaved record each; the payload arrays (owners, rows, …) are strided views of them.

    ``payload_specs`` maps a payload name to (trailing shape, dtype, fill value of new rows), in
    the order of the record; ``groups`` lists tuples of payload names of one trailing shape that
    are interleaved element by element (a learned model's next state, count and reward of one
    (action, slot) side by side). ``key_space``: the number of possible keys (codes 0 …
    key_space − 1), None when unbounded; the index is direct when owners · key_space · 4 bytes
    fit ``direct_budget``.
    """

    def __init__(
        self,
        owners: int,
        payload_specs: Mapping[str, tuple[tuple[int, ...], str, float]],
        rows: int = 1024,
        *,
        key_space: int | None = None,
        groups: Sequence[Sequence[str]] = (),
        direct_budget: int | None = None,
        reserve_bytes: int | None = None,
    ) -> None:
        if owners < 1:
            raise ValueError(f"owners: {owners} is not allowed; must be ≥ 1")
        self.owners = owners
        self.specs = {
            name: (tuple(shape), np.dtype(dt), fill)
            for name, (shape, dt, fill) in payload_specs.items()
        }
        self._offsets, self._strides, self.row_bytes = _record_layout(self.specs, groups)
        self._template = self._fill_template()
        budget = DIRECT_INDEX_BUDGET if direct_budget is None else direct_budget
        self.key_space = key_space
        self.direct = key_space is not None and owners * key_space * 4 <= budget
        reserve = ROW_RESERVE_BYTES if reserve_bytes is None else reserve_bytes
        rows = max(16, int(rows))
        cap = max(rows, reserve // max(1, owners * self.row_bytes))
        if key_space is not None:
            cap = max(rows, min(cap, key_space))
        self.size = np.zeros(owners, dtype=np.int64)
        self._buf = np.zeros((owners, cap, self.row_bytes), dtype=np.uint8)  # committed on use
        self._filled = 0
        self.keys: np.ndarray
        self.rowmap: np.ndarray
        if self.direct:
            assert key_space is not None
            self.keys = np.zeros((owners, max(key_space, 2 * cap)), dtype=np.int32)
            self.rowmap = np.zeros((owners, 0), dtype=np.int64)
        else:
            slots = 1 << int(np.ceil(np.log2(2 * rows)))
            self.keys = np.full((owners, slots), EMPTY, dtype=np.int64)
            self.rowmap = np.full((owners, slots), EMPTY, dtype=np.int64)
        self.payload: dict[str, np.ndarray] = {}
        self._fill_to(rows)

    # ------------------------------------------------------------------ layout

    def _fill_template(self) -> np.ndarray:
        row = np.zeros((1, 1, self.row_bytes), dtype=np.uint8)
        for name, view in self._views(row, 1).items():
            view[...] = self.specs[name][2]
        return row[0, 0]

    def _views(self, buf: np.ndarray, rows: int) -> dict[str, np.ndarray]:
        out = {}
        for name, (shape, dt, _) in self.specs.items():
            out[name] = np.ndarray(
                (buf.shape[0], rows, *shape),
                dtype=dt,
                buffer=buf,
                offset=self._offsets[name],
                strides=(buf.strides[0], buf.strides[1], *self._strides[name]),
            )
        return out

    def _fill_to(self, rows: int) -> None:
        """Rows 0 … rows − 1 of every owner hold their initial values (growing if needed)."""
        cap = self._buf.shape[1]
        if rows > cap:
            new_cap = max(rows, 2 * cap)
            buf = np.zeros((self.owners, new_cap, self.row_bytes), dtype=np.uint8)
            buf[:, : self._filled] = self._buf[:, : self._filled]
            self._buf = buf
            if self.direct and self.keys.shape[1] < 2 * new_cap:
                keys = np.zeros((self.owners, 2 * new_cap), dtype=np.int32)
                keys[:, : self.keys.shape[1]] = self.keys
                self.keys = keys
        if rows > self._filled:
            self._buf[:, self._filled : rows] = self._template
            self._filled = rows
        self.payload = self._views(self._buf, self._filled)

    # ------------------------------------------------------------------ SparseTable's interface

    @property
    def row_capacity(self) -> int:
        """Rows each owner can hold before :meth:`reserve` must fill more."""
        return self._filled

    def __getitem__(self, name: str) -> np.ndarray:
        return self.payload[name]

    def reserve(self, headroom: int) -> bool:
        """Make room for ``headroom`` more rows per owner (and, hashed, a load of at most one
        half). Returns whether the arrays changed (callers must then re-fetch them)."""
        need = int(self.size.max()) + int(headroom)
        grew = False
        if need > self._filled:
            ahead = max(1024, self._filled // 4)
            self._fill_to(max(need, min(self._buf.shape[1], self._filled + ahead)))
            grew = True
        if not self.direct and 2 * need > self.keys.shape[1]:
            self.keys, self.rowmap = _rehashed(self.keys, self.rowmap, need)
            grew = True
        return grew

    def row(self, owner: int, key: int) -> int:
        """The row of ``key`` for ``owner`` (−1 when absent)."""
        return int(find_row(self.keys, self.rowmap, owner, np.int64(key)))

    def visited_keys(self, owner: int) -> np.ndarray:
        """The keys of ``owner``'s rows, in row order."""
        out = np.empty(int(self.size[owner]), dtype=np.int64)
        if self.direct:
            index = self.keys[owner]
            used = np.flatnonzero(index)
            out[index[used].astype(np.int64) - 1] = used
        else:
            used = self.keys[owner] != EMPTY
            out[self.rowmap[owner, used]] = self.keys[owner, used]
        return out

    def nbytes(self) -> int:
        """Bytes of the index (all of a direct one) and of the rows filled so far."""
        if self.direct:
            index = self.owners * (self.key_space or 0) * 4
        else:
            index = self.keys.nbytes + self.rowmap.nbytes
        return int(index + self.size.nbytes + self.owners * self._filled * self.row_bytes)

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
        n = len(keys)
        for name in self.specs:
            data = np.asarray(arrays[f"{prefix}{name}"])
            if data.shape[1:] != self.specs[name][0] or len(data) != n:
                raise ValueError(f"{prefix}{name}: shape {data.shape} does not match the table")
        if self.direct and n and (keys.min() < 0 or keys.max() >= self.keys.shape[1]):
            raise ValueError(f"{prefix}keys: a state code outside the index")
        old = int(self.size[owner])
        self.size[owner] = 0
        self.reserve(n)
        if self.direct:
            self.keys[owner] = 0
        else:
            self.keys[owner] = EMPTY
            self.rowmap[owner] = EMPTY
        self._buf[owner, : max(old, n)] = self._template
        dup = insert_in_order(self.keys, self.rowmap, self.size, owner, keys)
        if dup >= 0:
            raise ValueError(f"{prefix}keys: duplicate state code {keys[dup]}")
        for name in self.specs:
            self.payload[name][owner, :n] = np.asarray(arrays[f"{prefix}{name}"])


def _record_layout(
    specs: Mapping[str, tuple[tuple[int, ...], np.dtype, float]], groups: Sequence[Sequence[str]]
) -> tuple[dict[str, int], dict[str, tuple[int, ...]], int]:
    """Byte offsets and in-record strides of every field, and the record size: fields in order,
    each aligned to its item size; a group's fields interleaved element by element."""
    group_of = {name: tuple(g) for g in groups for name in g}
    offsets: dict[str, int] = {}
    strides: dict[str, tuple[int, ...]] = {}
    at = 0
    align_all = 1
    for name, (shape, _, _) in specs.items():
        if name in offsets:
            continue
        members = group_of.get(name, (name,))
        if any(specs[m][0] != shape for m in members):
            raise ValueError(f"groups: {members} have different shapes")
        members = tuple(sorted(members, key=lambda m: -specs[m][1].itemsize))
        align = max(specs[m][1].itemsize for m in members)
        element = sum(specs[m][1].itemsize for m in members)
        element = -(-element // align) * align
        at = -(-at // align) * align
        inner = 0
        for m in members:
            offsets[m] = at + inner
            inner += specs[m][1].itemsize
            # C-order strides over the trailing shape, in elements of `element` bytes
            st = []
            step = element
            for extent in reversed(shape):
                st.append(step)
                step *= extent
            strides[m] = tuple(reversed(st))
        count = int(np.prod(shape, dtype=np.int64))
        at += element * count
        align_all = max(align_all, align)
    return offsets, strides, max(align_all, -(-at // align_all) * align_all)

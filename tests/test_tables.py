"""Both tables, direct and hashed, give every key inserted its row back across growth, and the
same rows whichever index is used."""

from __future__ import annotations

import numpy as np
import pytest

from drrql.tables import RowTable, SparseTable, find_or_insert, find_row

SPECS = {"q": ((5,), "float64", 0.0), "flags": ((), "int8", -1)}


def _fill(table, keys_per_owner: np.ndarray) -> list[list[int]]:
    rows = []
    for owner, keys in enumerate(keys_per_owner):
        got = []
        for start in range(0, len(keys), 100):  # grow between batches, as the kernels need
            table.reserve(100)
            for key in keys[start : start + 100]:
                row, _ = find_or_insert(table.keys, table.rowmap, table.size, owner, key)
                got.append(int(row))
        rows.append(got)
    return rows


@pytest.mark.parametrize(
    "make",
    [
        lambda: SparseTable(2, SPECS, rows=16),
        lambda: RowTable(2, SPECS, rows=16, key_space=50_000),
        lambda: RowTable(2, SPECS, rows=16, key_space=50_000, direct_budget=0),
    ],
    ids=["sparse", "direct", "hashed"],
)
def test_rows_survive_growth(make):
    rng = np.random.default_rng(7)
    keys = np.stack([rng.choice(50_000, 3_000, replace=False) for _ in range(2)]).astype(np.int64)
    table = make()
    rows = _fill(table, keys)
    assert rows == [list(range(3_000))] * 2  # rows in first-visit order
    for owner in range(2):
        assert [table.row(owner, int(k)) for k in keys[owner]] == rows[owner]
        assert find_row(table.keys, table.rowmap, owner, np.int64(50_001)) == -1
        assert list(table.visited_keys(owner)) == list(keys[owner])  # in row order
        assert (table["flags"][owner, :3_000] == -1).all()  # new rows hold the fill value

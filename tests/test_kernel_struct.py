"""drrql.kernel_struct: fields read the arrays themselves, in kernels with and without numba's
reference counting, and no call keeps a reference (a leak there kept every learner's tables)."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest
from numba import njit

from drrql.kernel_struct import KernelStruct, KernelStructType, define_kernel_struct


class PairType(KernelStructType):
    pass


class Pair(KernelStruct):
    FIELDS = ("counts", "values", "scale")


_pack_pair = define_kernel_struct(PairType, Pair)


@njit
def new_pair(values):
    return _pack_pair(values)


Pair.build = new_pair


@njit(_nrt=False)
def add_without_nrt(pair, k):
    pair.counts[k] += 1
    return pair.values[k] * pair.scale


@njit
def add_with_nrt(pair, k):
    pair.counts[k] += 10
    return pair.values.sum()


def make_pair() -> tuple[Pair, np.ndarray, np.ndarray]:
    counts, values = np.zeros(3, dtype=np.int64), np.array([1.0, 2.0, 4.0])
    return Pair.of(counts, values, 2.0), counts, values


def test_fields_are_the_arrays_in_both_kinds_of_kernel():
    pair, counts, values = make_pair()
    assert add_without_nrt(pair, 2) == 8.0
    assert add_with_nrt(pair, 1) == 7.0
    assert counts.tolist() == [0, 10, 1]
    assert pair.counts is counts and pair.values is values and pair.scale == 2.0
    halved = pair.replace(scale=1.0)
    assert add_without_nrt(halved, 0) == 1.0 and halved.values is values
    assert Pair.of(scale=3.0, values=values, counts=counts).scale == 3.0


def test_a_struct_by_name_needs_every_field_once():
    counts, values = np.zeros(3, dtype=np.int64), np.ones(3)
    with pytest.raises(TypeError, match="scale"):
        Pair.of(counts=counts, values=values)


def test_calls_keep_no_reference_and_the_arrays_are_freed_with_the_struct():
    pair, counts, values = make_pair()
    for k in range(50):
        add_without_nrt(pair, k % 3)
        add_with_nrt(pair, k % 3)
    assert pair._meminfo.refcount == 1
    alive = weakref.ref(counts)
    del pair, counts, values
    gc.collect()
    assert alive() is None

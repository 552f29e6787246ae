"""Atomic writes: complete or absent, ordinary permissions, nothing left behind on failure."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from drrql import atomic, render
from drrql.npzio import load_npz, save_npz
from drrql.task import HoseTask


def mode_of(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_files_get_ordinary_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        written = [
            atomic.atomic_write(tmp_path / "a.txt", "text"),
            render.save_png(HoseTask(), tmp_path / "start.png"),
            render.save_gif(HoseTask(), [(HoseTask().start_positions, None)], tmp_path / "s.gif"),
        ]
        save_npz(tmp_path / "t.npz", {"x": np.arange(3)})
        written.append(tmp_path / "t.npz")
    finally:
        os.umask(old)
    for path in written:
        assert mode_of(path) == 0o666 & ~umask, path
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "s.gif", "start.png", "t.npz"]
    np.testing.assert_array_equal(load_npz(tmp_path / "t.npz")["x"], np.arange(3))


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "x.txt"
    target.write_text("old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic.atomic_write(target, "new")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["x.txt"]
    with pytest.raises(KeyboardInterrupt), atomic.atomic_path(tmp_path / "y.bin") as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert os.listdir(tmp_path) == ["x.txt"]

"""Deterministic, atomic ``.npz`` files: the same arrays always give the same bytes.

NumPy's ``savez`` stamps each zip entry with the current time; these files carry a fixed stamp,
so result folders of identical runs are byte-identical. Writes go to a temporary sibling first.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .atomic import atomic_path

_STAMP = (1980, 1, 1, 0, 0, 0)


def save_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` (name → array) to ``path`` as a compressed .npz, atomically."""
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_STAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue())


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an .npz file, loaded into memory."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}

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
#: zlib level: 1 deflates learner tables (mostly zeros and −1) 2–3× faster than the default 6
#: for files a few percent larger; the bytes still depend only on the arrays.
COMPRESS_LEVEL = 1
#: Arrays larger than this are streamed into the archive (no second copy in memory).
_STREAM_BYTES = 16 * 2**20


def save_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` (name → array) to ``path`` as a compressed .npz, atomically."""
    with (
        atomic_path(path) as tmp,
        zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=COMPRESS_LEVEL) as zf,
    ):
        for name in sorted(arrays):
            array = np.asarray(arrays[name])
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_STAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            # open(info, "w") reads the level from the entry, not the archive (Python < 3.13
            # names it _compresslevel), and would deflate at zlib's default 6: 2.4x slower
            info._compresslevel = COMPRESS_LEVEL  # type: ignore[attr-defined]
            if array.nbytes > _STREAM_BYTES:
                with zf.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, array, allow_pickle=False)
                continue
            buf = io.BytesIO()
            np.lib.format.write_array(buf, array, allow_pickle=False)
            zf.writestr(info, buf.getvalue(), compresslevel=COMPRESS_LEVEL)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an .npz file, loaded into memory."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}

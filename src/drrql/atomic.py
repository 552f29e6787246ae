"""Atomic file writes: a file that exists under its name is complete.

Every result file of the project (run files, checkpoints, figures, reports, pictures) is written
to a hidden temporary sibling, flushed to disk, given ordinary permissions (``0o666`` less the
umask: 0644 under the usual umask 022), then renamed onto its name. A killed writer leaves at
most a temporary sibling, whose name contains :data:`TMP_MARK`.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

#: Part of every temporary sibling's name: ``.<name>.tmp-<pid><suffix>``.
TMP_MARK = ".tmp-"


def file_mode() -> int:
    """The permissions of a newly created ordinary file under this process's umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def temp_sibling(path: str | os.PathLike[str]) -> Path:
    """The temporary name beside ``path`` that this process writes first (suffix kept, so
    libraries that pick a format from the extension still do)."""
    path = Path(path)
    return path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}{path.suffix}")


def fsync_file(path: str | os.PathLike[str]) -> None:
    """Flush a written file's contents to disk."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on success it becomes ``path``.

    On any exception (KeyboardInterrupt included) the temporary file is removed and ``path`` is
    left as it was.
    """
    path = Path(path)
    tmp = temp_sibling(path)
    try:
        yield tmp
        fsync_file(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_file(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` and flush it to disk (not atomic by itself:
    for files inside a folder that is itself renamed into place)."""
    path = Path(path)
    with open(path, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        write_file(tmp, data)
    return Path(path)


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Flush a folder's entries (a rename into it) to disk, where the platform allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def is_temp_of(name: str, stem: str) -> bool:
    """Whether ``name`` is a temporary sibling this module writes for the file or folder
    ``stem`` (``.<stem>.tmp-<pid>`` with an optional suffix), and nothing else."""
    prefix = f".{stem}{TMP_MARK}"
    if not name.startswith(prefix):
        return False
    rest = name[len(prefix) :]
    digits = len(rest) - len(rest.lstrip("0123456789"))
    return digits > 0 and rest[digits:] == Path(stem).suffix


def writable_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` (a file or folder still to be created or replaced) cannot be written, or None.

    The nearest existing folder above it must be a folder this process can create files in;
    that is tried for real (a probe file is created and removed), since permission bits do not
    tell the whole story (read-only mounts, root, ACLs).
    """
    path = Path(os.path.abspath(path))
    ancestor = path.parent
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{ancestor} is not a folder"
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=f".drrql-probe{TMP_MARK}", dir=ancestor)
    except OSError as err:
        return f"cannot create files in {ancestor}: {err.strerror or err}"
    os.close(fd)
    os.unlink(probe)
    return None

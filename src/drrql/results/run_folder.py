"""Run folders: written atomically, checked, read back by the aggregation and the plots.

A run folder holds ``manifest.json`` (full config, seed, versions, timings, memory, counts),
``evaluations.csv`` (episode, policy, return, outcome, length, cycles), ``tip_cells.csv``
(episode, tip_cells) and ``tables.npz`` (the learner's arrays, see the learners' ``state_arrays``).

Atomicity: everything is written into a hidden sibling folder, flushed, then renamed into place,
so a folder that exists is complete; a killed run leaves at most a ``.tmp-`` sibling behind.

Integrity: the manifest is the commit record. It is written last and records the size and
SHA-256 of every other file (``files``) and the SHA-256 of its own contents less the timing
fields (``content_sha256``). :func:`verify_run` checks all of it; a run counts as finished only
when every check passes, and plots and reports refuse a run folder that fails one, by name.
The timing fields (:data:`TIMING_KEYS`) are measurements of the process that ran (seconds,
memory); everything else in a manifest is a function of the config and seed, so a resumed run's
manifest equals an uninterrupted one's apart from those fields.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..atomic import atomic_write, fsync_dir, temp_sibling, write_file
from ..npzio import save_npz

EVALUATION_COLUMNS = ("episode", "policy", "return", "outcome", "length", "cycles")
#: Manifest fields that measure the process rather than the run: they differ between two runs
#: of the same config and seed (``allocated_bytes`` counts the tables' spare capacity, which
#: depends on how the tables grew: a resumed run's tables are allocated to fit at load time).
TIMING_KEYS = (
    "wall_seconds",
    "train_seconds",
    "train_seconds_at_points",
    "compile_seconds",
    "eval_seconds",
    "peak_memory_mb",
    "written_at",
    "allocated_bytes",
)
#: The manifest layout: 2 adds ``files``, ``content_sha256``, ``allocated_bytes``.
MANIFEST_VERSION = 2
#: The files a run folder's manifest records, in the order they are written.
RUN_FILES = ("evaluations.csv", "tip_cells.csv", "tables.npz")
#: Files that ``drrql plot``, ``drrql report`` and ``drrql export`` add to a run folder.
DERIVED_FILES = ("figures", "report.md", "optimum.json", "results.csv", "results.parquet")
#: A manifest larger than this is not one of ours.
MANIFEST_MAX_BYTES = 16 * 2**20


def git_revision() -> str | None:
    """The git revision of the package's source tree, if it lives in a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far, in MB."""
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2**20


def check_out_dir(out: Path, overwrite: bool) -> None:
    """Refuse an existing non-empty folder unless ``overwrite``."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out: {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(
            f"--out: {out} exists and is not empty (use --overwrite to replace it)"
        )


def not_a_train_run(folder: Path) -> str | None:
    """Why ``folder`` (existing, not empty) is not a ``drrql train`` run folder that may be
    replaced, or None when it is one: a manifest.json of ours that belongs to no experiment,
    beside nothing but run files and what plot and report add."""
    if (folder / "experiment.json").exists():
        return "it is an experiment folder (it holds experiment.json)"
    if unfinished_run(folder):
        return None  # a stopped run's live log: nothing to keep
    if not (folder / "manifest.json").is_file():
        return "it is not a run folder (no manifest.json)"
    others = sorted(
        p.name
        for p in folder.iterdir()
        if p.name not in (*RUN_FILES, "manifest.json", *DERIVED_FILES)
    )
    if others:
        shown = ", ".join(others[:3]) + (" …" if len(others) > 3 else "")
        return f"it holds files that are not a run's ({shown})"
    try:
        manifest = json.loads((folder / "manifest.json").read_bytes()[:MANIFEST_MAX_BYTES])
    except (OSError, ValueError):
        return None  # a damaged run folder of ours: replacing it loses nothing
    if isinstance(manifest, dict) and manifest.get("experiment"):
        name = (
            manifest["experiment"].get("name") if isinstance(manifest["experiment"], dict) else ""
        )
        return f"it is a run of experiment {name!r}; rerun the experiment to recompute it"
    return None


def file_record(path: Path) -> dict[str, Any]:
    """``{"size": bytes, "sha256": hex}`` of a file, read back from disk."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            digest.update(chunk)
            size += len(chunk)
    return {"size": size, "sha256": digest.hexdigest()}


def content_digest(manifest: dict[str, Any]) -> str:
    """SHA-256 of a manifest's contents less its timing fields and this digest itself."""
    body = {k: v for k, v in manifest.items() if k not in TIMING_KEYS and k != "content_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def state_bytes(arrays: dict[str, np.ndarray]) -> int:
    """Bytes of a learner's saved arrays (its used rows, without spare capacity)."""
    return int(sum(np.asarray(a).nbytes for a in arrays.values()))


def manifest_of(
    result: Any,
    wall_seconds: float,
    extra: dict[str, Any] | None = None,
    *,
    files: dict[str, dict[str, Any]] | None = None,
    arrays: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The manifest of a RunResult (``extra`` entries are added at the top level; ``files``: the
    records of the other files; ``arrays``: the learner's state arrays, when already built)."""
    learner = result.learner
    firsts = {}
    for policy in {e.policy for e in result.evaluations}:
        first = result.first_goal(policy)
        tips = dict(result.tip_cells)
        firsts[policy] = (
            {
                "episode": first.episode,
                "length": first.length,
                "cycles": first.cycles,
                "tip_cells": tips.get(first.episode),
            }
            if first
            else None
        )
    import numba

    if arrays is None:
        arrays = learner.state_arrays()
    manifest = {
        "format_version": MANIFEST_VERSION,
        "package": "drrql",
        "version": __version__,
        "git_revision": git_revision(),
        "config": result.config.to_dict(),
        "seed": result.seed,
        "local_moves": result.local_moves,
        "episodes": result.config.learner.episodes,
        "first_train_goal_episode": result.first_train_goal,
        "first_greedy_goal": firsts,
        # the count after all n_e episodes (tip_cells.csv has it at the evaluation points)
        "tip_cells_final": learner.tip_cells,
        "visited_states": learner.visited_states(),
        "table_bytes": state_bytes(arrays),
        "allocated_bytes": learner.nbytes(),
        "wall_seconds": wall_seconds,
        "train_seconds": result.train_seconds,
        "train_seconds_at_points": {str(e): t for e, t in result.train_seconds_at.items()},
        "compile_seconds": result.compile_seconds,
        "eval_seconds": result.eval_seconds,
        "peak_memory_mb": peak_memory_mb(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "machine": f"{platform.system()} {platform.machine()} ({os.cpu_count()} cores)",
        **(extra or {}),
        "files": files or {},
    }
    manifest["content_sha256"] = content_digest(manifest)
    return manifest


def evaluations_csv(result: Any) -> str:
    """The text of a run's evaluations.csv."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EVALUATION_COLUMNS)
    for e in result.evaluations:
        writer.writerow([e.episode, e.policy, repr(e.ret), e.outcome, e.length, e.cycles])
    return buf.getvalue()


def tip_cells_csv(result: Any) -> str:
    return "episode,tip_cells\n" + "".join(f"{ep},{count}\n" for ep, count in result.tip_cells)


def write_run(
    out: Path | str,
    result: Any,
    wall_seconds: float,
    overwrite: bool = False,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write the run folder ``out`` atomically (see the module docstring): the result files
    first, then the manifest that records them, then one rename."""
    out = Path(out)
    check_out_dir(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(out)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    old: Path | None = None
    try:
        arrays = result.learner.state_arrays()
        write_file(tmp / "evaluations.csv", evaluations_csv(result))
        write_file(tmp / "tip_cells.csv", tip_cells_csv(result))
        save_npz(tmp / "tables.npz", arrays)
        files = {name: file_record(tmp / name) for name in RUN_FILES}
        manifest = manifest_of(result, wall_seconds, extra, files=files, arrays=arrays)
        write_file(tmp / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        fsync_dir(tmp)
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp, out)
        else:
            os.replace(tmp, out)
        fsync_dir(out.parent)
    except BaseException:
        if old is not None and old.exists() and not out.exists():
            os.replace(old, out)  # interrupted between the two renames: put the old one back
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out


# --------------------------------------------------------------------------- live logs

#: The header line of every evaluations.csv.
EVALUATIONS_HEADER = ",".join(EVALUATION_COLUMNS) + "\n"


class LiveLog:
    """A run's evaluations.csv, appended to as the evaluations happen (a callable for
    :func:`drrql.protocol.train`'s ``on_evaluation``).

    The file always holds the header and the evaluations done so far, in the format and order of
    the finished run folder's ``evaluations.csv`` (:func:`evaluations_csv`), so at the end of the
    run it is byte-identical to it. Each evaluation point's lines go out in one ``write`` on a
    file opened for appending: a reader sees whole lines (a kill mid-write can leave at most a
    cut last line, which :func:`read_live_evaluations` drops and the next writer cuts off).

    Resuming: a run is a function of (config, seed), so what a killed run logged is a prefix of
    what its resumption logs; the file is kept (cut to its last whole line) and each later point
    adds only the lines it does not hold yet. A file that is not such a prefix (another config)
    is replaced, atomically, by the run's own lines.

    The live file is never part of a manifest: a run folder's manifest records the copy that
    :func:`write_run` writes once the run is over, which never grows.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._text: str | None = None

    def open(self) -> None:
        """Create the file (and its folder), or keep what an earlier try of the run logged."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            data = self.path.read_bytes().decode("utf-8")
        except (OSError, UnicodeDecodeError):  # none yet, or not ours: start it anew
            data = ""
        whole = data[: data.rfind("\n") + 1]
        if not whole.startswith(EVALUATIONS_HEADER):
            whole = EVALUATIONS_HEADER
            atomic_write(self.path, whole)
        elif len(whole) != len(data):
            os.truncate(self.path, len(whole.encode("utf-8")))
        self._text = whole

    def __call__(self, result: Any) -> None:
        """Bring the file up to ``result.evaluations`` (called at every evaluation point)."""
        if self._text is None:
            self.open()
        assert self._text is not None
        full = evaluations_csv(result)
        if full.startswith(self._text):
            new = full[len(self._text) :].encode("utf-8")
            if new:
                fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
                try:
                    view = memoryview(new)
                    while view:
                        view = view[os.write(fd, view) :]
                finally:
                    os.close(fd)
        elif not self._text.startswith(full):
            atomic_write(self.path, full)  # not this run's lines: start over with its own
        else:
            return  # the file is ahead: the resumed run is redoing points it already holds
        self._text = full

    def remove(self) -> None:
        """Remove the live file and its folder when that is left empty (the run is written)."""
        self.path.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            self.path.parent.rmdir()


def live_path(out: Path, run_id: str) -> Path:
    """Where a running run appends its evaluations (:class:`LiveLog`):
    ``OUT/live/<run_id>/evaluations.csv``, removed once the run folder is written."""
    return out / "live" / run_id / "evaluations.csv"


def read_live_evaluations(path: Path | str) -> list[dict[str, Any]]:
    """The whole rows of a live evaluations.csv (a cut last line is left out), typed."""
    data = Path(path).read_bytes().decode("utf-8", errors="replace")
    rows = list(csv.DictReader(io.StringIO(data[: data.rfind("\n") + 1])))
    return [_typed(r) for r in rows]


def unfinished_run(folder: Path | str) -> bool:
    """Whether ``folder`` holds only a live evaluations.csv, no manifest: a ``drrql train`` run
    that was stopped before it finished (nothing in it is kept)."""
    folder = Path(folder)
    try:
        names = sorted(p.name for p in folder.iterdir())
    except OSError:
        return False
    return names == ["evaluations.csv"]


def read_evaluations(run_dir: Path | str) -> list[dict[str, Any]]:
    """The rows of a run's evaluations.csv, typed."""
    with open(Path(run_dir) / "evaluations.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return [_typed(r) for r in rows]


def _typed(r: dict[str, Any]) -> dict[str, Any]:
    r["episode"], r["length"], r["cycles"] = int(r["episode"]), int(r["length"]), int(r["cycles"])
    r["return"] = float(r["return"])
    return r


def read_tip_cells(run_dir: Path | str) -> list[tuple[int, int]]:
    """(episode, tip_cells) pairs of a run."""
    with open(Path(run_dir) / "tip_cells.csv", encoding="utf-8") as fh:
        return [(int(r["episode"]), int(r["tip_cells"])) for r in csv.DictReader(fh)]


def read_manifest(run_dir: Path | str) -> dict[str, Any]:
    with open(Path(run_dir) / "manifest.json", encoding="utf-8") as fh:
        return json.load(fh)


# --------------------------------------------------------------------------- integrity


class ResultsFolderError(ValueError):
    """The folder is neither an experiment folder nor a run folder, or holds no finished run."""


class RunIntegrityError(ResultsFolderError):
    """A run folder that fails its manifest's checks; ``file`` names the file at fault."""

    def __init__(self, path: Path | str, file: str, problem: str) -> None:
        self.path = Path(path)
        self.file = file
        self.problem = problem
        super().__init__(f"{path}: {file}: {problem}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def verify_run(run_dir: Path | str, expect: dict[str, Any] | None = None) -> dict[str, Any]:
    """Check a run folder against its manifest; returns the manifest.

    Raises :class:`RunIntegrityError` naming the file at fault when manifest.json is missing,
    unreadable, of another format or edited, when a recorded file is missing or its size or
    SHA-256 differ, or (with ``expect``: ``config``, ``seed`` and optionally ``run_id``) when
    the run is another one. Sizes are compared before any file is hashed.
    """
    run_dir = Path(run_dir)

    def bad(file: str, problem: str) -> RunIntegrityError:
        return RunIntegrityError(run_dir, file, problem)

    path = run_dir / "manifest.json"
    try:
        size = path.stat().st_size
        if size > MANIFEST_MAX_BYTES:
            raise bad("manifest.json", f"{size:,} bytes, not a manifest")
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise bad("manifest.json", "missing (the run never finished)") from None
    except OSError as err:
        raise bad("manifest.json", f"cannot be read ({err.strerror or err})") from None
    except ValueError as err:  # JSONDecodeError and UnicodeDecodeError alike
        raise bad("manifest.json", f"is not valid JSON ({err})") from None
    if not isinstance(manifest, dict):
        raise bad("manifest.json", "is not a JSON object")
    version = manifest.get("format_version")
    if version != MANIFEST_VERSION:
        raise bad(
            "manifest.json",
            f"format_version {version!r}, not {MANIFEST_VERSION}: written without checksums "
            "(by an older drrql) or not a manifest; the run cannot be checked",
        )
    if manifest.get("content_sha256") != content_digest(manifest):
        raise bad("manifest.json", "its contents do not match their SHA-256 (edited or corrupted)")
    for key in TIMING_KEYS:
        value = manifest.get(key)
        if key == "train_seconds_at_points" and value is not None:
            if not isinstance(value, dict) or not all(map(_is_number, value.values())):
                raise bad("manifest.json", f"{key} = {value!r} is not a table of numbers")
        elif value is not None and not (_is_number(value) or key == "written_at"):
            raise bad("manifest.json", f"{key} = {value!r} is not a number")
    files = manifest.get("files")
    if not isinstance(files, dict) or sorted(files) != sorted(RUN_FILES):
        raise bad("manifest.json", f"does not record the files {', '.join(RUN_FILES)}")
    records: list[tuple[str, int, str]] = []
    for name in RUN_FILES:
        record = files[name]
        size_ = record.get("size") if isinstance(record, dict) else None
        digest = record.get("sha256") if isinstance(record, dict) else None
        if not isinstance(size_, int) or not isinstance(digest, str):
            raise bad("manifest.json", f"its record of {name} is not a size and a SHA-256")
        records.append((name, size_, digest))
    for name, size_, _ in records:
        target = run_dir / name
        if not target.is_file():
            raise bad(name, "missing")
        actual = target.stat().st_size
        if actual != size_:
            raise bad(name, f"{actual:,} bytes; manifest.json records {size_:,}")
    for name, _, digest in records:
        if file_record(run_dir / name)["sha256"] != digest:
            raise bad(name, "its SHA-256 differs from the one manifest.json records")
    if expect is not None:
        wanted = json.loads(json.dumps(expect["config"]))
        if manifest.get("config") != wanted or manifest.get("seed") != expect["seed"]:
            raise bad("manifest.json", "belongs to another run (its config or seed differ)")
        run_id = expect.get("run_id")
        meta = manifest.get("experiment")
        if run_id is not None and (not isinstance(meta, dict) or meta.get("run_id") != run_id):
            raise bad("manifest.json", f"belongs to another run (not {run_id})")
    return manifest

"""Run folders: written atomically, read back by the aggregation and the plots.

A run folder holds ``manifest.json`` (full config, seed, versions, timings, memory, counts),
``evaluations.csv`` (episode, policy, return, outcome, length, cycles), ``tip_cells.csv``
(episode, tip_cells) and ``tables.npz`` (the learner's arrays, see the learners' ``state_arrays``).

Atomicity: everything is written into a hidden sibling folder, flushed, then renamed into place,
so a folder that exists is complete; a killed run leaves at most a ``.tmp-`` sibling behind.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .npzio import save_npz

EVALUATION_COLUMNS = ("episode", "policy", "return", "outcome", "length", "cycles")
TIMING_KEYS = (
    "wall_seconds",
    "train_seconds",
    "compile_seconds",
    "eval_seconds",
    "peak_memory_mb",
    "written_at",
)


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


def manifest_of(
    result: Any, wall_seconds: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The manifest of a RunResult (``extra`` entries are added at the top level)."""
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

    return {
        "format_version": 1,
        "package": "drrql",
        "version": __version__,
        "git_revision": git_revision(),
        "config": result.config.to_dict(),
        "seed": result.seed,
        "local_moves": result.local_moves,
        "episodes": result.config.learner.episodes,
        "first_train_goal_episode": result.first_train_goal,
        "first_greedy_goal": firsts,
        "tip_cells_final": result.tip_cells[-1][1] if result.tip_cells else learner.tip_cells,
        "visited_states": learner.visited_states(),
        "table_bytes": learner.nbytes(),
        "wall_seconds": wall_seconds,
        "train_seconds": result.train_seconds,
        "compile_seconds": result.compile_seconds,
        "eval_seconds": result.eval_seconds,
        "peak_memory_mb": peak_memory_mb(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "machine": f"{platform.system()} {platform.machine()} ({os.cpu_count()} cores)",
        **(extra or {}),
    }


def evaluations_csv(result: Any) -> str:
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
    """Write the run folder ``out`` atomically (see the module docstring)."""
    out = Path(out)
    check_out_dir(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        _write_text(
            tmp / "manifest.json",
            json.dumps(manifest_of(result, wall_seconds, extra), indent=2, sort_keys=True) + "\n",
        )
        _write_text(tmp / "evaluations.csv", evaluations_csv(result))
        _write_text(tmp / "tip_cells.csv", tip_cells_csv(result))
        save_npz(tmp / "tables.npz", result.learner.state_arrays())
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_text(path: Path, text: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def read_evaluations(run_dir: Path | str) -> list[dict[str, Any]]:
    """The rows of a run's evaluations.csv, typed."""
    with open(Path(run_dir) / "evaluations.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["episode"], r["length"], r["cycles"] = (
            int(r["episode"]),
            int(r["length"]),
            int(r["cycles"]),
        )
        r["return"] = float(r["return"])
    return rows


def read_tip_cells(run_dir: Path | str) -> list[tuple[int, int]]:
    """(episode, tip_cells) pairs of a run."""
    with open(Path(run_dir) / "tip_cells.csv", encoding="utf-8") as fh:
        return [(int(r["episode"]), int(r["tip_cells"])) for r in csv.DictReader(fh)]


def read_manifest(run_dir: Path | str) -> dict[str, Any]:
    with open(Path(run_dir) / "manifest.json", encoding="utf-8") as fh:
        return json.load(fh)

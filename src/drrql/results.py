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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .atomic import temp_sibling, write_file
from .learners import registry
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
    tmp = temp_sibling(out)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        write_file(
            tmp / "manifest.json",
            json.dumps(manifest_of(result, wall_seconds, extra), indent=2, sort_keys=True) + "\n",
        )
        write_file(tmp / "evaluations.csv", evaluations_csv(result))
        write_file(tmp / "tip_cells.csv", tip_cells_csv(result))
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


# --------------------------------------------------------------------------- results folders


class ResultsFolderError(ValueError):
    """The folder is neither an experiment folder nor a run folder, or holds no finished run."""


@dataclass(frozen=True)
class Run:
    """One finished run folder, read."""

    run_id: str
    path: Path
    manifest: dict[str, Any]
    evaluations: list[dict[str, Any]]  # rows of evaluations.csv, typed
    tip_cells: list[tuple[int, int]]  # (episode, tip cells)
    label: str
    preset: str
    learner: str
    episodes: int
    seed: int


@dataclass(frozen=True)
class Group:
    """The runs (seeds) of one (label, preset, n_e)."""

    label: str
    preset: str
    episodes: int
    runs: tuple[Run, ...]

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.label, self.preset, self.episodes)

    @property
    def learner(self) -> str:
        return self.runs[0].learner

    @property
    def exploration(self) -> str | None:
        return self.runs[0].manifest.get("config", {}).get("learner", {}).get("exploration")

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(r.seed for r in self.runs)

    @property
    def policies(self) -> tuple[str, ...]:
        """The greedy policies evaluated, in order of first appearance."""
        seen: dict[str, None] = {}
        for run in self.runs:
            for row in run.evaluations:
                seen.setdefault(row["policy"], None)
        return tuple(seen)

    def name(self) -> str:
        """``label · preset · n_e 10,000``."""
        return f"{self.label} · {self.preset} · n_e {self.episodes:,}"


@dataclass(frozen=True)
class Results:
    """A results folder, read: its groups in the order the experiment lists them."""

    root: Path
    kind: str  # "experiment" or "run"
    name: str
    description: str
    groups: tuple[Group, ...]
    missing: tuple[str, ...]  # run ids listed in experiment.json without a finished folder

    @property
    def runs(self) -> tuple[Run, ...]:
        return tuple(r for g in self.groups for r in g.runs)

    @property
    def presets(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(g.preset for g in self.groups))

    @property
    def episode_counts(self) -> tuple[int, ...]:
        """The distinct n_e, ascending."""
        return tuple(sorted({g.episodes for g in self.groups}))


def folder_kind(directory: Path | str) -> str | None:
    """The kind of a results folder: "experiment", "run", or None when it is neither."""
    directory = Path(directory)
    if (directory / "experiment.json").is_file():
        return "experiment"
    if (directory / "manifest.json").is_file():
        return "run"
    return None


def load_results(directory: Path | str) -> Results:
    """Read an experiment folder or a run folder (see the module docstring)."""
    directory = Path(directory)
    kind = folder_kind(directory)
    if kind is None:
        raise ResultsFolderError(
            f"{directory}: not an experiment folder (no experiment.json) "
            "nor a run folder (no manifest.json)"
        )
    if kind == "run":
        run = _read_run(directory, None, directory.name)
        groups: tuple[Group, ...] = (Group(run.label, run.preset, run.episodes, (run,)),)
        return Results(directory, "run", directory.name, "", groups, ())

    try:
        with open(directory / "experiment.json", encoding="utf-8") as fh:
            spec = json.load(fh)
        listed = list(spec["runs"])
    except (ValueError, KeyError, TypeError) as err:
        raise ResultsFolderError(
            f"{directory / 'experiment.json'}: not a readable experiment file ({err})"
        ) from None
    runs: list[Run] = []
    missing: list[str] = []
    for entry in listed:
        run_dir = directory / "runs" / str(entry["run_id"])
        if not (run_dir / "manifest.json").is_file():
            missing.append(str(entry["run_id"]))
            continue
        runs.append(_read_run(run_dir, entry, str(entry["run_id"])))
    if not runs:
        raise ResultsFolderError(
            f"{directory}: no finished run yet ({len(listed)} listed in experiment.json)"
        )
    by_key: dict[tuple[str, str, int], list[Run]] = {}
    for run in runs:
        by_key.setdefault((run.label, run.preset, run.episodes), []).append(run)
    groups = tuple(
        Group(label, preset, episodes, tuple(sorted(members, key=lambda r: r.seed)))
        for (label, preset, episodes), members in by_key.items()
    )
    return Results(
        directory,
        "experiment",
        str(spec.get("name", directory.name)),
        str(spec.get("description", "")),
        groups,
        tuple(missing),
    )


def _read_run(run_dir: Path, entry: dict[str, Any] | None, run_id: str) -> Run:
    try:
        manifest = read_manifest(run_dir)
        evaluations = read_evaluations(run_dir)
        tips = read_tip_cells(run_dir)
        config = manifest["config"]
        learner = str(config["learner"]["learner"])
        episodes = int(config["learner"]["episodes"])
        seed = int(manifest["seed"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ResultsFolderError(f"{run_dir}: not a readable run folder ({err})") from None
    meta = manifest.get("experiment") or {}
    entry = entry or {}
    label = str(meta.get("label") or entry.get("label") or registry.display_name(learner))
    preset = str(meta.get("preset") or entry.get("preset") or config.get("preset", "paper"))
    return Run(run_id, run_dir, manifest, evaluations, tips, label, preset, learner, episodes, seed)

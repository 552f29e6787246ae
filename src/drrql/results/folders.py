"""Results folders read: an experiment folder or a run folder as groups of (label, preset, n_e)
whose runs were checked against their manifests."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..learners import registry
from .run_folder import (
    ResultsFolderError,
    RunIntegrityError,
    read_evaluations,
    read_tip_cells,
    verify_run,
)

# --------------------------------------------------------------------------- results folders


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
    for i, entry in enumerate(listed):
        run_id = entry.get("run_id") if isinstance(entry, dict) else None
        if not isinstance(run_id, str) or not run_id or run_id in (".", "..") or "/" in run_id:
            raise ResultsFolderError(
                f"{directory / 'experiment.json'}: runs[{i}] has no usable run_id ({run_id!r})"
            )
        run_dir = directory / "runs" / run_id
        if not (run_dir / "manifest.json").is_file():
            missing.append(run_id)
            continue
        runs.append(_read_run(run_dir, entry, run_id))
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
        manifest = verify_run(run_dir)
    except RunIntegrityError as err:
        how = (
            "rerun 'drrql experiment' on this folder to recompute it"
            if entry is not None
            else "train it again"
        )
        raise RunIntegrityError(
            err.path, err.file, f"{err.problem}; the run folder is not usable ({how})"
        ) from None
    try:
        evaluations = read_evaluations(run_dir)
        tips = read_tip_cells(run_dir)
        config = manifest["config"]
        learner = str(config["learner"]["learner"])
        episodes = int(config["learner"]["episodes"])
        seed = int(manifest["seed"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ResultsFolderError(f"{run_dir}: not a readable run folder ({err})") from None
    meta = manifest.get("experiment") or {}
    if not isinstance(meta, dict):
        meta = {}
    entry = entry or {}
    label = str(meta.get("label") or entry.get("label") or registry.display_name(learner))
    preset = str(meta.get("preset") or entry.get("preset") or config.get("preset", "paper"))
    return Run(run_id, run_dir, manifest, evaluations, tips, label, preset, learner, episodes, seed)

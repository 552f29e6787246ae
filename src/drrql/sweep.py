"""Experiments: a TOML definition expanded into runs, executed on a local pool or on Ray.

An experiment file (shipped ones live in ``drrql/experiments/*.toml``)::

    name = "exp1"
    description = "…"
    seeds = [0, 1, 2]
    episodes = [10000, 20000]          # n_e values
    presets = ["paper", "authors-code"]
    [overrides]                        # fields for every run (task or learner fields)
    eval_every = 500
    [[case]]                           # one per learner setting
    learner = "drrql-msav"
    label = "drrql-msav"               # optional, defaults to the learner
    presets = ["paper"]                # optional, overrides the top-level list
    [case.overrides]                   # optional fields of this case
    exploration = "softmax"

Every (case, preset, n_e, seed) is one run, identified by ``<label>__<preset>__ne<n_e>__s<seed>``.
Everything is validated before anything runs: an unknown key or a bad value is refused with the
key named, and no folder is created.

Output folder: ``experiment.json`` (the expanded runs), ``runs/<run_id>/`` (one run folder each,
written atomically by :func:`drrql.results.write_run`) and ``checkpoints/`` while runs are in
flight. Rerunning the same command skips finished runs and resumes unfinished ones from their
last checkpoint; the result files are identical to those of an uninterrupted sweep (timings
aside), on either backend.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .atomic import atomic_write
from .config import PRESETS, RunConfig
from .errors import ConfigError
from .learners.registry import learner_names

TOP_KEYS = {"name", "description", "seeds", "episodes", "presets", "overrides", "case"}
CASE_KEYS = {"learner", "label", "presets", "episodes", "overrides"}
#: Default checkpoint spacing: every max(5000, n_e / 20) episodes (at most ~20 saves per run).
DEFAULT_CHECKPOINT_EVERY: int | None = None


def checkpoint_spacing(checkpoint_every: int | None, episodes: int) -> int:
    """Episodes between checkpoints: the given K, or the default for a run of ``episodes``."""
    if checkpoint_every is None:
        return max(5000, episodes // 20)
    return checkpoint_every


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment."""

    run_id: str
    label: str
    preset: str
    learner: str
    episodes: int
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)

    def config(self) -> RunConfig:
        return RunConfig.from_overrides(
            {**self.overrides, "learner": self.learner, "episodes": self.episodes},
            preset=self.preset,
        )


@dataclass(frozen=True)
class Experiment:
    """An expanded experiment: its name, description and runs."""

    name: str
    description: str
    runs: tuple[RunSpec, ...]

    def to_json(self) -> str:
        data = {
            "name": self.name,
            "description": self.description,
            "runs": [asdict(r) for r in self.runs],
        }
        return json.dumps(data, indent=2, sort_keys=True) + "\n"


def shipped_experiments() -> list[str]:
    """Names of the experiments shipped with the package."""
    folder = resources.files("drrql") / "experiments"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_experiment(name_or_path: str) -> Experiment:
    """An experiment by shipped name (``exp1``) or TOML file path, fully validated."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or (path.is_file() and name_or_path not in shipped_experiments()):
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(
                "experiment", f"cannot read {name_or_path!r}: {err.strerror or err}"
            ) from None
    elif name_or_path in shipped_experiments():
        text = (resources.files("drrql") / "experiments" / f"{name_or_path}.toml").read_text(
            encoding="utf-8"
        )
    else:
        raise ConfigError(
            "experiment",
            f"{name_or_path!r} is neither a TOML file nor a shipped experiment ({', '.join(shipped_experiments())})",
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("experiment", f"{name_or_path}: not valid TOML ({err})") from None
    return parse_experiment(data)


def _int_list(value: Any, key: str, lo: int) -> list[int]:
    values = value if isinstance(value, list) else [value]
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(key, f"{v!r} is not allowed; must be an integer ≥ {lo}")
    if not values:
        raise ConfigError(key, "must not be empty")
    return list(values)


def _presets(value: Any, key: str) -> list[str]:
    values = value if isinstance(value, list) else [value]
    for v in values:
        if v not in PRESETS:
            raise ConfigError(key, f"{v!r} is not a preset; allowed: {', '.join(PRESETS)}")
    return list(values)


def parse_experiment(data: dict[str, Any]) -> Experiment:
    """Expand and validate a parsed experiment file."""
    for key in data:
        if key not in TOP_KEYS:
            raise ConfigError(key, f"unknown key; allowed: {', '.join(sorted(TOP_KEYS))}")
    name = data.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError("name", f"{name!r} is not allowed; a non-empty name without '/'")
    seeds = _int_list(data.get("seeds", [0, 1, 2]), "seeds", 0)
    episodes = _int_list(data.get("episodes", [10_000]), "episodes", 1)
    presets = _presets(data.get("presets", ["paper"]), "presets")
    common = data.get("overrides", {})
    if not isinstance(common, dict):
        raise ConfigError("overrides", "must be a table of field = value")
    cases = data.get("case", [])
    if not isinstance(cases, list) or not cases:
        raise ConfigError("case", "at least one [[case]] table is needed")
    runs: list[RunSpec] = []
    labels: set[str] = set()
    for c, case in enumerate(cases):
        where = f"case[{c}]"
        for key in case:
            if key not in CASE_KEYS:
                raise ConfigError(
                    f"{where}.{key}", f"unknown key; allowed: {', '.join(sorted(CASE_KEYS))}"
                )
        learner = case.get("learner")
        if learner not in learner_names():
            raise ConfigError(
                f"{where}.learner",
                f"{learner!r} is not a learner; allowed: {', '.join(learner_names())}",
            )
        label = case.get("label", learner)
        if not isinstance(label, str) or not label or "__" in label or "/" in label:
            raise ConfigError(
                f"{where}.label", f"{label!r} is not allowed; a name without '/' or '__'"
            )
        if label in labels:
            raise ConfigError(
                f"{where}.label", f"{label!r} is used twice; give each case its own label"
            )
        labels.add(label)
        overrides = {**common, **case.get("overrides", {})}
        case_presets = (
            _presets(case["presets"], f"{where}.presets") if "presets" in case else presets
        )
        case_episodes = (
            _int_list(case["episodes"], f"{where}.episodes", 1) if "episodes" in case else episodes
        )
        for preset in case_presets:
            for n_e in case_episodes:
                spec0 = RunSpec("", label, preset, learner, n_e, seeds[0], overrides)
                try:
                    spec0.config()
                except ConfigError as err:
                    raise ConfigError(f"{where}.{err.field}", str(err).split(": ", 1)[1]) from None
                for seed in seeds:
                    run_id = f"{label}__{preset}__ne{n_e}__s{seed}"
                    runs.append(RunSpec(run_id, label, preset, learner, n_e, seed, overrides))
    return Experiment(name, str(data.get("description", "")), tuple(runs))


# --------------------------------------------------------------------------- running


def run_one(
    spec: RunSpec,
    out_dir: str,
    experiment: str,
    checkpoint_every: int | None = DEFAULT_CHECKPOINT_EVERY,
) -> dict[str, Any]:
    """Run one spec into ``out_dir/runs/<run_id>`` (resuming its checkpoint); returns its summary."""
    from .protocol import train
    from .results import write_run

    out = Path(out_dir)
    target = out / "runs" / spec.run_id
    if (target / "manifest.json").exists():
        return {"run_id": spec.run_id, "skipped": True}
    checkpoints = out / "checkpoints"
    checkpoints.mkdir(parents=True, exist_ok=True)
    checkpoint = checkpoints / f"{spec.run_id}.npz"
    t0 = time.perf_counter()
    result = train(
        spec.config(),
        spec.seed,
        progress=False,
        checkpoint=checkpoint,
        checkpoint_every=checkpoint_spacing(checkpoint_every, spec.episodes),
    )
    extra = {
        "experiment": {
            "name": experiment,
            "run_id": spec.run_id,
            "label": spec.label,
            "preset": spec.preset,
        }
    }
    write_run(target, result, time.perf_counter() - t0, overwrite=True, extra=extra)
    checkpoint.unlink(missing_ok=True)
    firsts = {
        p: (e.episode if (e := result.first_goal(p)) else None)
        for p in ("round_robin", "composed", "joint")
    }
    return {
        "run_id": spec.run_id,
        "skipped": False,
        "seconds": time.perf_counter() - t0,
        "local_moves": result.local_moves,
        "tip_cells": result.tip_cells[-1][1] if result.tip_cells else 0,
        "first_goal": {p: e for p, e in firsts.items() if e is not None},
    }


def summary_line(summary: dict[str, Any]) -> str:
    """The one-line report of a finished run."""
    if summary.get("skipped"):
        return f"{summary['run_id']}: already done"
    goal = (
        ", ".join(f"{p} goal at {e}" for p, e in summary["first_goal"].items())
        or "greedy never reached the goal"
    )
    return (
        f"{summary['run_id']}: {summary['seconds']:.1f} s, {summary['local_moves']:,} local moves, "
        f"tip cells {summary['tip_cells']}, {goal}"
    )


def run_experiment(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    checkpoint_every: int | None = DEFAULT_CHECKPOINT_EVERY,
    progress: bool | None = None,
    echo: Any = print,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``experiment`` into ``out_dir`` (see the module docstring)."""
    if backend not in ("local", "ray"):
        raise ConfigError("backend", f"{backend!r} is not allowed; choose local or ray")
    if workers is not None and workers < 1:
        raise ConfigError("workers", f"{workers} is not allowed; must be ≥ 1")
    out = Path(out_dir)
    _write_experiment_json(out, experiment)
    todo = [s for s in experiment.runs if not (out / "runs" / s.run_id / "manifest.json").exists()]
    done_before = len(experiment.runs) - len(todo)
    if done_before:
        echo(f"{done_before} of {len(experiment.runs)} runs already done; {len(todo)} to go")
    bar = _bar(len(experiment.runs), done_before, experiment.name, progress)
    summaries: list[dict[str, Any]] = []

    def finished(summary: dict[str, Any]) -> None:
        summaries.append(summary)
        line = summary_line(summary)
        if bar is not None:
            bar.write(line)
            bar.update(1)
        else:
            echo(line)

    # the longest runs first, so the pool's tail is short
    todo.sort(key=lambda s: (-s.episodes, s.run_id))
    if backend == "ray":
        _run_on_ray(todo, out, experiment.name, workers, address, checkpoint_every, finished)
    else:
        _run_on_pool(todo, out, experiment.name, workers, checkpoint_every, finished)
    if bar is not None:
        bar.close()
    checkpoints = out / "checkpoints"
    if checkpoints.is_dir():
        for stale in checkpoints.glob(".*.tmp-*"):  # half-written by a killed worker
            stale.unlink(missing_ok=True)
        if not any(checkpoints.iterdir()):
            checkpoints.rmdir()
    for stale in (out / "runs").glob(".*.tmp-*") if (out / "runs").is_dir() else ():
        shutil.rmtree(stale, ignore_errors=True)
    return summaries


def _write_experiment_json(out: Path, experiment: Experiment) -> None:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "experiment.json"
    text = experiment.to_json()
    if path.exists() and path.read_text(encoding="utf-8") != text:
        raise ConfigError(
            "out",
            f"{out} holds another experiment (its experiment.json differs); choose another --out",
        )
    atomic_write(path, text)


def _run_on_pool(todo, out, name, workers, checkpoint_every, finished) -> None:
    if not todo:
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        for spec in todo:
            finished(run_one(spec, str(out), name, checkpoint_every))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = mp.get_context("spawn")  # no forked numba or thread state
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=context) as pool:
        futures = [pool.submit(run_one, spec, str(out), name, checkpoint_every) for spec in todo]
        for future in as_completed(futures):
            finished(future.result())


def _run_on_ray(todo, out, name, workers, address, checkpoint_every, finished) -> None:
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", "ray is not installed; pip install 'drrql[ray]'") from None
    if not todo:
        return
    scratch = ray_scratch_dir(out)
    scratch.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RAY_TMPDIR", str(scratch))
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["_temp_dir"] = str(scratch)
            if workers:
                kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=1)(run_one)
        pending = [remote.remote(spec, str(out.resolve()), name, checkpoint_every) for spec in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            finished(ray.get(ready[0]))
    finally:
        if started_here:
            ray.shutdown()


def ray_scratch_dir(out: Path) -> Path:
    """Ray's scratch folder: ``OUT/ray-tmp``, unless that path is too long for the Unix sockets Ray
    puts under it (107 bytes in all), then a short folder in the system's temp named after OUT."""
    scratch = (out / "ray-tmp").resolve()
    if len(str(scratch)) <= 40:
        return scratch
    import hashlib
    import tempfile

    digest = hashlib.sha1(str(scratch).encode()).hexdigest()[:10]
    return Path(tempfile.gettempdir()) / f"drrql-ray-{digest}"


def _bar(total: int, initial: int, name: str, enabled: bool | None) -> Any:
    import sys

    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"{name} runs", unit="run", dynamic_ncols=True)

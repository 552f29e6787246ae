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
    layout = "six-robots"              # optional: a shipped task (drrql.layouts)
    [case.overrides]                   # optional fields of this case (over the layout's)
    exploration = "softmax"

Every (case, preset, n_e, seed) is one run, identified by ``<label>__<preset>__ne<n_e>__s<seed>``.
Everything is validated before anything runs: an unknown key or a bad value is refused with the
key named, and no folder is created. Names and labels are 1 … 64 characters of letters, digits
and ``. _ + -`` starting with a letter or digit (so never hidden or temporary-looking), labels
without ``__``; seeds, episode counts, presets and cases must not repeat; an expansion must give
at least one run and at most :data:`MAX_RUNS`.

Output folder: ``experiment.json`` (the expanded runs), ``runs/<run_id>/`` (one run folder each,
written atomically by :func:`drrql.results.write_run`; its manifest records every file's size
and SHA-256), and while runs are in flight ``checkpoints/`` and ``live/<run_id>/evaluations.csv``
(each running run's evaluations so far, appended as they happen: :class:`drrql.results.LiveLog`;
removed once the run folder is written, which holds the same file). ``--out`` must be new, empty, or
this experiment's folder, and writable; one sweep at a time holds it (``.drrql-lock``).
Rerunning the same command skips finished runs, recomputes a run whose files fail their
manifest's checks (the damaged folder is moved to ``quarantine/``, and the line says why), and
resumes unfinished ones from their last checkpoint; the result files are identical to those of
an uninterrupted sweep (timings aside), on either backend.

Interrupts: the first SIGINT (Ctrl-C) or SIGTERM stops handing out runs and asks the running
ones to save a checkpoint and stop; :class:`drrql.errors.SweepInterruptedError` then says what
is kept. A second one ends the workers at once (the last checkpoints still resume correctly).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .atomic import atomic_write, is_temp_of, writable_problem
from .config import PRESETS, RunConfig, learner_fields
from .errors import (
    ConfigError,
    SweepFailedError,
    SweepInterruptedError,
    TrainingStoppedError,
)
from .layouts import layout_fields
from .learners.registry import learner_names
from .task import task_fields

TOP_KEYS = {"name", "description", "seeds", "episodes", "presets", "overrides", "case"}
CASE_KEYS = {"learner", "label", "presets", "episodes", "overrides", "layout"}
#: Default checkpoint spacing: every max(5000, n_e / 20) episodes (at most ~20 saves per run).
DEFAULT_CHECKPOINT_EVERY: int | None = None
#: Names and labels: a letter or digit, then letters, digits, ``.``, ``_``, ``+``, ``-``.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
NAME_MAX = 64
#: Largest seed (seeds are 64-bit signed integers in TOML).
SEED_MAX = 2**63 - 1
#: Most runs one experiment may expand to.
MAX_RUNS = 100_000
#: Most parallel workers.
MAX_WORKERS = 1024
#: Seconds per training episode and worker used for the estimate, low and high: measured here on
#: the paper's task (``quick``: 0.4 ms at n_e = 3,000; ``exp1``: 1.9 ms at n_e = 10^4 – 2·10^4).
ESTIMATE_SECONDS_PER_EPISODE = (0.0004, 0.002)
LOCK_NAME = ".drrql-lock"
STOP_NAME = ".drrql-stop"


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
    if "\0" in name_or_path:
        raise ConfigError("experiment", f"{name_or_path!r} is not a name or a path (NUL)")
    path = Path(name_or_path)
    if path.suffix == ".toml" or (path.is_file() and name_or_path not in shipped_experiments()):
        try:
            if path.is_file() and path.stat().st_size > 16 * 2**20:
                raise ConfigError("experiment", f"{name_or_path}: larger than 16 MB")
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(
                "experiment", f"cannot read {name_or_path!r}: {err.strerror or err}"
            ) from None
        except UnicodeDecodeError:
            raise ConfigError("experiment", f"{name_or_path}: not a UTF-8 text file") from None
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


def check_name(value: Any, key: str, what: str = "name") -> str:
    """A name or label (see the module docstring), else a ConfigError naming ``key``."""
    rule = (
        f"a {what} is 1 … {NAME_MAX} characters of letters, digits and . _ + - starting with a "
        "letter or digit"
    )
    if not isinstance(value, str):
        raise ConfigError(key, f"{value!r} is not allowed; {rule}")
    if len(value) > NAME_MAX:
        raise ConfigError(key, f"{value[:20]!r}… ({len(value)} characters) is too long; {rule}")
    if not NAME_PATTERN.fullmatch(value):
        raise ConfigError(key, f"{value!r} is not allowed; {rule}")
    if ".tmp" in value.lower():
        raise ConfigError(key, f"{value!r} is not allowed; it looks like a temporary file's name")
    return value


def _as_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


def _int_list(value: Any, key: str, lo: int, hi: int) -> list[int]:
    values = _as_list(value)
    if not values:
        raise ConfigError(key, "must not be empty")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(key, f"{v!r} is not allowed; must be an integer in {lo} … {hi:,}")
    _no_repeats(values, key)
    return list(values)


def _no_repeats(values: list[Any], key: str) -> None:
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            raise ConfigError(key, f"{v!r} is given twice; each value gives its own runs")
        seen.add(v)


def _presets(value: Any, key: str) -> list[str]:
    values = _as_list(value)
    if not values:
        raise ConfigError(key, f"must not be empty; allowed: {', '.join(PRESETS)}")
    for v in values:
        if not isinstance(v, str) or v not in PRESETS:
            raise ConfigError(key, f"{v!r} is not a preset; allowed: {', '.join(PRESETS)}")
    _no_repeats(values, key)
    return list(values)


def _overrides(value: Any, key: str) -> dict[str, Any]:
    """A table of run-config fields: names checked here, values by the config."""
    if not isinstance(value, dict):
        raise ConfigError(key, f"{value!r} is not allowed; must be a table of field = value")
    allowed = set(task_fields()) | set(learner_fields())
    for name, v in value.items():
        if name in ("learner", "episodes"):
            raise ConfigError(
                f"{key}.{name}",
                "is set by each [[case]] ('learner') and the 'episodes' list, not in overrides",
            )
        if name not in allowed:
            raise ConfigError(
                f"{key}.{name if name.strip() else repr(name)}",
                "unknown field; allowed: " + ", ".join(sorted(allowed)),
            )
        try:
            json.dumps(v)  # non-finite numbers are the config's to refuse, by name
        except (TypeError, ValueError):
            raise ConfigError(
                f"{key}.{name}", f"{v!r} is not allowed; must be a number, string, boolean or list"
            ) from None
    return dict(value)


def parse_experiment(data: dict[str, Any]) -> Experiment:
    """Expand and validate a parsed experiment file."""
    if not isinstance(data, dict):
        raise ConfigError("experiment", "must be a table of keys")
    for key in data:
        if key not in TOP_KEYS:
            raise ConfigError(
                key if key.strip() else repr(key),
                f"unknown key; allowed: {', '.join(sorted(TOP_KEYS))}",
            )
    name = check_name(data.get("name"), "name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError("description", f"{description!r} is not allowed; must be a string")
    seeds = _int_list(data.get("seeds", [0, 1, 2]), "seeds", 0, SEED_MAX)
    episodes = _int_list(data.get("episodes", [10_000]), "episodes", 1, 10**9)
    presets = _presets(data.get("presets", ["paper"]), "presets")
    common = _overrides(data.get("overrides", {}), "overrides")
    cases = data.get("case", [])
    if not isinstance(cases, list) or not cases:
        raise ConfigError("case", "at least one [[case]] table is needed")
    runs: list[RunSpec] = []
    labels: set[str] = set()
    contents: dict[str, int] = {}
    for c, case in enumerate(cases):
        where = f"case[{c}]"
        if not isinstance(case, dict):
            raise ConfigError(where, f"{case!r} is not allowed; each case is a [[case]] table")
        for key in case:
            if key not in CASE_KEYS:
                raise ConfigError(
                    f"{where}.{key if key.strip() else repr(key)}",
                    f"unknown key; allowed: {', '.join(sorted(CASE_KEYS))}",
                )
        learner = case.get("learner")
        if not isinstance(learner, str) or learner not in learner_names():
            raise ConfigError(
                f"{where}.learner",
                f"{learner!r} is not a learner; allowed: {', '.join(learner_names())}",
            )
        label = check_name(case.get("label", learner), f"{where}.label", "label")
        if "__" in label:
            raise ConfigError(f"{where}.label", f"{label!r} is not allowed; no '__' in a label")
        if label in labels:
            raise ConfigError(
                f"{where}.label", f"{label!r} is used twice; give each case its own label"
            )
        labels.add(label)
        own = _overrides(case.get("overrides", {}), where)
        shipped: dict[str, Any] = {}
        if "layout" in case:  # a shipped task's fields, under the case's own overrides
            if not isinstance(case["layout"], str):
                raise ConfigError(f"{where}.layout", f"{case['layout']!r} is not a layout name")
            try:
                shipped = layout_fields(case["layout"])
            except ConfigError as err:
                raise ConfigError(f"{where}.layout", str(err).split(": ", 1)[1]) from None
        overrides = {**common, **shipped, **own}
        case_presets = (
            _presets(case["presets"], f"{where}.presets") if "presets" in case else presets
        )
        case_episodes = (
            _int_list(case["episodes"], f"{where}.episodes", 1, 10**9)
            if "episodes" in case
            else episodes
        )
        content = json.dumps([learner, case_presets, case_episodes, overrides], sort_keys=True)
        if content in contents:
            raise ConfigError(
                where,
                f"gives the same runs as case[{contents[content]}] (same learner, presets, "
                "episodes and overrides); drop one",
            )
        contents[content] = c
        if len(runs) + len(case_presets) * len(case_episodes) * len(seeds) > MAX_RUNS:
            raise ConfigError("case", f"the experiment expands to more than {MAX_RUNS:,} runs")
        for preset in case_presets:
            for n_e in case_episodes:
                spec0 = RunSpec("", label, preset, learner, n_e, seeds[0], overrides)
                try:
                    spec0.config()
                except ConfigError as err:
                    origin = (
                        " (set in the top-level [overrides])"
                        if err.field in common and err.field not in own
                        else ""
                    )
                    raise ConfigError(
                        f"{where}.{err.field}", str(err).split(": ", 1)[1] + origin
                    ) from None
                for seed in seeds:
                    run_id = f"{label}__{preset}__ne{n_e}__s{seed}"
                    runs.append(RunSpec(run_id, label, preset, learner, n_e, seed, overrides))
    return Experiment(name, description, tuple(runs))


# --------------------------------------------------------------------------- running


def checkpoint_path(out: Path, run_id: str) -> Path:
    """Where a run's checkpoint lives in an experiment folder."""
    return out / "checkpoints" / f"{run_id}.npz"


def live_path(out: Path, run_id: str) -> Path:
    """Where a running run appends its evaluations (:class:`drrql.results.LiveLog`):
    ``OUT/live/<run_id>/evaluations.csv``, removed once the run folder is written."""
    return out / "live" / run_id / "evaluations.csv"


def run_one(
    spec: RunSpec,
    out_dir: str,
    experiment: str,
    checkpoint_every: int | None = DEFAULT_CHECKPOINT_EVERY,
    should_stop: Callable[[], bool] | None = None,
    stop_file: str | None = None,
    tensorboard: str | None = None,
) -> dict[str, Any]:
    """Run one spec into ``out_dir/runs/<run_id>`` (resuming its checkpoint); returns its summary.

    ``should_stop`` (a callable) or ``stop_file`` (a path whose existence asks to stop) make
    the run save a checkpoint and return early, with ``status`` "stopped" (or "not started").
    ``tensorboard``: a folder; the run's evaluations are also logged to ``<it>/<run_id>``
    (:class:`drrql.tblog.TensorBoardLog`).
    """
    from .protocol import remove_checkpoint, train
    from .results import LiveLog, write_run
    from .tblog import chain

    def stop() -> bool:
        return bool(
            (should_stop is not None and should_stop())
            or (stop_file is not None and os.path.exists(stop_file))
        )

    if stop():
        return {"run_id": spec.run_id, "status": "not started"}
    out = Path(out_dir)
    target = out / "runs" / spec.run_id
    checkpoint = checkpoint_path(out, spec.run_id)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    live = LiveLog(live_path(out, spec.run_id))
    live.open()
    board = None
    if tensorboard is not None:
        from .tblog import TensorBoardLog

        board = TensorBoardLog(Path(tensorboard) / spec.run_id)
    t0 = time.perf_counter()
    try:
        result = train(
            spec.config(),
            spec.seed,
            progress=False,
            on_evaluation=chain(live, board),
            checkpoint=checkpoint,
            checkpoint_every=checkpoint_spacing(checkpoint_every, spec.episodes),
            should_stop=stop,
            on_event=notes.append,
        )
    except TrainingStoppedError as stopped:
        if board is not None:
            board.close()
        return {
            "run_id": spec.run_id,
            "status": "stopped",
            "episode": stopped.episode,
            "episodes": spec.episodes,
            "checkpoint": stopped.checkpoint,
            "notes": notes,
        }
    extra = {
        "experiment": {
            "name": experiment,
            "run_id": spec.run_id,
            "label": spec.label,
            "preset": spec.preset,
        }
    }
    write_run(target, result, time.perf_counter() - t0, overwrite=True, extra=extra)
    remove_checkpoint(checkpoint)
    live.remove()
    if board is not None:
        board.close()
    firsts = {
        p: (e.episode if (e := result.first_goal(p)) else None)
        for p in ("round_robin", "composed", "joint")
    }
    return {
        "run_id": spec.run_id,
        "status": "done",
        "skipped": False,
        "seconds": time.perf_counter() - t0,
        "local_moves": result.local_moves,
        "tip_cells": result.tip_cells_final,
        "first_goal": {p: e for p, e in firsts.items() if e is not None},
        "notes": notes,
    }


def summary_line(summary: dict[str, Any]) -> str:
    """The one-line report of a run's outcome."""
    run_id = summary["run_id"]
    status = summary.get("status", "skipped" if summary.get("skipped") else "done")
    if status == "skipped":
        return f"{run_id}: already done"
    if status == "not started":
        return f"{run_id}: not started"
    if status == "stopped":
        kept = (
            "checkpoint kept" if summary.get("checkpoint") else "nothing to keep yet (no episode)"
        )
        return (
            f"{run_id}: stopped after {summary['episode']:,} of {summary['episodes']:,} "
            f"episodes; {kept}"
        )
    if status == "failed":
        return f"{run_id}: FAILED: {summary['error']}"
    if status == "killed":
        return f"{run_id}: ended at once; its last checkpoint (if any) is kept"
    goal = (
        ", ".join(f"{p} goal at {e}" for p, e in summary["first_goal"].items())
        or "greedy never reached the goal"
    )
    return (
        f"{run_id}: {summary['seconds']:.1f} s, {summary['local_moves']:,} local moves, "
        f"tip cells {summary['tip_cells']}, {goal}"
    )


class _Signals:
    """Counts SIGINT and SIGTERM while a sweep runs (only in the main thread). With
    ``raise_second`` (runs in this process), the second one raises KeyboardInterrupt."""

    def __init__(self, raise_second: bool) -> None:
        self.raise_second = raise_second
        self.count = 0
        self.first: int | None = None
        self._old: dict[int, Any] = {}

    def handle(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.first is None:
            self.first = signum
        if self.count >= 2 and self.raise_second:
            raise KeyboardInterrupt

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            old = signal.signal(signum, self.handle)
            self._old.setdefault(signum, old)

    def restore(self) -> None:
        for signum, old in self._old.items():
            signal.signal(signum, old)
        self._old.clear()


@contextmanager
def _ignoring_signals() -> Iterator[None]:
    """SIGINT and SIGTERM ignored meanwhile: a process started now inherits that (so a worker
    is never hit by a Ctrl-C meant for the sweep while it starts)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def estimate_text(runs: tuple[RunSpec, ...] | list[RunSpec], workers: int) -> str:
    """A rough time estimate for ``runs`` on ``workers`` workers (see
    :data:`ESTIMATE_SECONDS_PER_EPISODE`)."""
    episodes = sum(r.episodes for r in runs)
    lanes = max(1, min(workers, len(runs)))
    lo, hi = (episodes * c / lanes for c in ESTIMATE_SECONDS_PER_EPISODE)
    return (
        f"{episodes:,} training episodes; estimate {_duration(lo)} – {_duration(hi)} on "
        f"{lanes} worker(s) (0.4 – 2 ms per episode on the paper's task here)"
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
    tensorboard: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``experiment`` into ``out_dir`` (see the module docstring).

    ``tensorboard``: a folder; each run's evaluations are also logged to ``<it>/<run_id>`` for
    TensorBoard (needs tensorboardX or torch: ``pip install 'drrql[tensorboard]'``).

    Returns the summaries of the runs done now. Raises :class:`drrql.errors.ConfigError` before
    any work for a bad argument or ``--out``, :class:`drrql.errors.SweepInterruptedError` after
    SIGINT / SIGTERM, and :class:`drrql.errors.SweepFailedError` when some runs failed (the
    others are kept).
    """
    if backend not in ("local", "ray"):
        raise ConfigError("backend", f"{backend!r} is not allowed; choose local or ray")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS
    ):
        raise ConfigError("workers", f"{workers!r} is not allowed; must be in 1 … {MAX_WORKERS}")
    if address is not None and backend != "ray":
        raise ConfigError("address", "is for a Ray cluster: use it with --backend ray")
    if checkpoint_every is not None and (
        isinstance(checkpoint_every, bool)
        or not isinstance(checkpoint_every, int)
        or checkpoint_every < 0
    ):
        raise ConfigError(
            "checkpoint_every", f"{checkpoint_every!r} is not allowed; must be an integer ≥ 0"
        )
    if not experiment.runs:
        raise ConfigError("experiment", f"{experiment.name} has no runs")
    board = None
    if tensorboard is not None:
        from .tblog import summary_writer_class

        try:
            summary_writer_class()
        except ImportError as err:
            raise ConfigError("tensorboard", str(err)) from None
        board = str(Path(tensorboard).resolve())
    out = Path(out_dir)
    text = experiment.to_json()
    _check_out(out, text)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        atomic_write(out / "experiment.json", text)
        (out / STOP_NAME).unlink(missing_ok=True)
        todo = _unfinished(experiment, out, echo)
        lanes = workers or os.cpu_count() or 1
        total = len(experiment.runs)
        echo(
            f"{experiment.name}: {total} runs, {total - len(todo)} already done, "
            f"{len(todo)} to go" + (f"; {estimate_text(todo, lanes)}" if todo else "")
        )
        summaries = _run_todo(
            experiment, out, todo, backend, workers, address, checkpoint_every, progress, echo,
            board,
        )  # fmt: skip
    return summaries


def _check_out(out: Path, text: str) -> None:
    """Refuse an ``--out`` that is not new, empty or this experiment's folder, or not writable."""
    if out.exists() and not out.is_dir():
        raise ConfigError("out", f"{out} exists and is not a folder")
    if out.is_dir():
        path = out / "experiment.json"
        if path.is_file():
            try:
                same = path.read_text(encoding="utf-8") == text
            except (OSError, UnicodeDecodeError):
                same = False
            if not same:
                raise ConfigError(
                    "out",
                    f"{out} holds another experiment (its experiment.json differs); "
                    "choose another --out",
                )
        elif any(p.name not in (LOCK_NAME, STOP_NAME) for p in out.iterdir()):
            raise ConfigError(
                "out",
                f"{out} is not empty and holds no experiment.json (not an experiment folder); "
                "choose a new or empty --out",
            )
    problem = writable_problem(out / "experiment.json")
    if problem:
        raise ConfigError("out", f"{out} cannot be written: {problem}")


@contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold ``OUT/.drrql-lock`` (an advisory lock, freed by the kernel when the process dies)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise ConfigError(
                "out",
                f"{out} is in use by another drrql experiment (pid {holder}); wait for it to "
                "end, or choose another --out",
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def _unfinished(experiment: Experiment, out: Path, echo: Any) -> list[RunSpec]:
    """The runs still to do: those without a run folder that passes its checks. A damaged or
    foreign run folder is moved to ``OUT/quarantine/`` and reported."""
    from .protocol import remove_checkpoint
    from .results import RunIntegrityError, verify_run

    todo = []
    for spec in experiment.runs:
        target = out / "runs" / spec.run_id
        if not target.exists():
            todo.append(spec)
            continue
        try:
            verify_run(
                target,
                {"config": spec.config().to_dict(), "seed": spec.seed, "run_id": spec.run_id},
            )
            remove_checkpoint(checkpoint_path(out, spec.run_id))  # left by a kill after the write
        except RunIntegrityError as err:
            if err.file == "manifest.json" and not (target / "manifest.json").exists():
                todo.append(spec)  # an empty or partial folder: nothing to keep
                continue
            moved = _quarantine(out, target)
            echo(f"{spec.run_id}: {err.file}: {err.problem}; recomputing it (moved to {moved})")
            todo.append(spec)
    return todo


def _quarantine(out: Path, target: Path) -> Path:
    folder = out / "quarantine"
    folder.mkdir(exist_ok=True)
    k = 1
    while (moved := folder / f"{target.name}.{k}").exists():
        k += 1
    os.replace(target, moved)
    return moved


def _run_todo(
    experiment: Experiment,
    out: Path,
    todo: list[RunSpec],
    backend: str,
    workers: int | None,
    address: str | None,
    checkpoint_every: int | None,
    progress: bool | None,
    echo: Any,
    tensorboard: str | None = None,
) -> list[dict[str, Any]]:
    total = len(experiment.runs)
    bar = _bar(total, total - len(todo), experiment.name, progress) if todo else None
    summaries: list[dict[str, Any]] = []

    def say(line: str) -> None:
        if bar is not None:
            bar.write(line)
        else:
            echo(line)

    def finished(summary: dict[str, Any]) -> None:
        summaries.append(summary)
        for note in summary.get("notes") or ():
            say(f"{summary['run_id']}: {note}")
        if summary.get("status") != "not started":
            say(summary_line(summary))
        if bar is not None and summary.get("status") == "done":
            bar.update(1)

    # the longest runs first, so the pool's tail is short
    todo = sorted(todo, key=lambda s: (-s.episodes, s.run_id))
    lanes = workers or os.cpu_count() or 1
    in_process = backend == "local" and (lanes == 1 or len(todo) == 1)
    signals = _Signals(raise_second=in_process)
    signals.install()
    killed = False
    try:
        if not todo:
            pass
        elif backend == "ray":
            killed = _run_on_ray(
                todo,
                out,
                experiment.name,
                workers,
                address,
                (checkpoint_every, tensorboard),
                finished,
                signals,
                say,
            )
        elif in_process:
            killed = _run_here(
                todo, out, experiment.name, (checkpoint_every, tensorboard), finished, signals, say
            )
        else:
            killed = _run_on_pool(
                todo, out, experiment.name, lanes, (checkpoint_every, tensorboard), finished,
                signals, say,
            )  # fmt: skip
    finally:
        signals.restore()
        if bar is not None:
            bar.close()
        if not (killed and backend == "ray"):
            _cleanup(out, experiment)
    failures = {s["run_id"]: s["error"] for s in summaries if s.get("status") == "failed"}
    if signals.first is not None:
        done = sum(1 for s in experiment.runs if (out / "runs" / s.run_id).is_dir())
        kept = sum(
            1
            for s in experiment.runs
            if not (out / "runs" / s.run_id).is_dir()
            and any(
                p.exists()
                for p in (
                    checkpoint_path(out, s.run_id),
                    checkpoint_path(out, s.run_id).with_name(f"{s.run_id}.prev.npz"),
                )
            )
        )
        raise SweepInterruptedError(signals.first, done, total, kept, str(out))
    if failures:
        raise SweepFailedError(failures)
    return summaries


def _run_here(todo, out, name, options, finished, signals, say) -> bool:
    """Every run in this process, one after the other; returns whether it was ended at once.
    ``options``: (checkpoint_every, tensorboard) of :func:`run_one`."""
    checkpoint_every, tensorboard = options
    asked = [False]

    def should_stop() -> bool:
        if signals.count and not asked[0]:
            asked[0] = True
            say("interrupt: no new runs; saving the running run's checkpoint (again: at once)")
        return signals.count > 0

    for spec in todo:
        if signals.count:
            break
        try:
            summary = run_one(
                spec, str(out), name, checkpoint_every, should_stop=should_stop,
                tensorboard=tensorboard,
            )  # fmt: skip
        except KeyboardInterrupt:
            finished({"run_id": spec.run_id, "status": "killed"})
            return True
        except Exception as err:
            summary = {"run_id": spec.run_id, "status": "failed", "error": _error_text(err)}
        finished(summary)
    return False


def _error_text(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def _pool_worker(conn: Any, out: str, name: str, options: tuple[int | None, str | None]) -> None:
    """A pool worker: runs the specs its pipe brings, one at a time, and sends back summaries.

    It ignores SIGINT (the sweep coordinates: a "stop" message asks the running run to save a
    checkpoint and stop) and takes SIGTERM, or the sweep's end of the pipe closing, as "stop".
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    checkpoint_every, tensorboard = options
    flag = [False]

    def on_term(signum: int, frame: Any) -> None:
        flag[0] = True

    signal.signal(signal.SIGTERM, on_term)

    def should_stop() -> bool:
        try:
            while not flag[0] and conn.poll():
                if conn.recv() in ("stop", None):
                    flag[0] = True
        except (EOFError, OSError):
            flag[0] = True  # the sweep is gone
        return flag[0]

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if not isinstance(msg, RunSpec):
            return
        try:
            summary = run_one(
                msg, out, name, checkpoint_every, should_stop=should_stop, tensorboard=tensorboard
            )
        except Exception as err:
            summary = {"run_id": msg.run_id, "status": "failed", "error": _error_text(err)}
        try:
            conn.send(summary)
        except (OSError, ValueError):
            return
        if flag[0]:
            return


class _Worker:
    def __init__(self, ctx: Any, out: Path, name: str, options: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        with _ignoring_signals():
            self.proc = ctx.Process(
                target=_pool_worker, args=(child, str(out), name, options), daemon=True
            )
            self.proc.start()
        child.close()
        self.spec: RunSpec | None = None

    def send(self, msg: Any) -> bool:
        try:
            self.conn.send(msg)
            return True
        except (OSError, ValueError):
            return False

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()


def _run_on_pool(todo, out, name, lanes, options, finished, signals, say) -> bool:
    """Every run on ``lanes`` spawned worker processes, handed out one at a time; returns
    whether the workers were ended at once (a second signal)."""
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    context = mp.get_context("spawn")  # no forked numba or thread state
    queue = deque(todo)
    pool = [_Worker(context, out, name, options) for _ in range(min(lanes, len(todo)))]
    seen = 0
    stopping = killed = False
    try:
        while True:
            for w in pool:
                if w.spec is None and queue and not stopping:
                    spec = queue.popleft()
                    if w.send(spec):
                        w.spec = spec
                    else:
                        queue.appendleft(spec)
            busy = [w for w in pool if w.spec is not None]
            if not busy:
                if stopping or not queue:
                    break
                pool = [w for w in pool if w.proc.is_alive()] or [
                    _Worker(context, out, name, options)
                ]
                continue
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.1)
            for w in busy:
                assert w.spec is not None
                summary = None
                if w.conn in ready or w.proc.sentinel in ready:
                    try:
                        summary = w.conn.recv() if w.conn.poll() else None
                    except (EOFError, OSError):
                        summary = None
                    if summary is None and not w.proc.is_alive():
                        w.proc.join()
                        summary = {
                            "run_id": w.spec.run_id,
                            "status": "failed",
                            "error": f"its worker died (exit code {w.proc.exitcode})",
                        }
                if summary is not None:
                    w.spec = None
                    finished(summary)
            dead = [w for w in pool if w.spec is None and not w.proc.is_alive()]
            for w in dead:
                pool.remove(w)
                w.proc.join()
                w.conn.close()
                if queue and not stopping:
                    pool.append(_Worker(context, out, name, options))
            if signals.count > seen:
                if seen == 0:
                    stopping = True
                    running = [w for w in pool if w.spec is not None]
                    say(
                        f"interrupt: no new runs; asking {len(running)} running run(s) to save a "
                        "checkpoint and stop (again: end them at once)"
                    )
                    for w in running:
                        w.send("stop")
                if signals.count >= 2:
                    killed = True
                    for w in pool:
                        w.kill()
                    for w in pool:
                        if w.spec is not None:
                            finished({"run_id": w.spec.run_id, "status": "killed"})
                            w.spec = None
                    break
                seen = signals.count
    finally:
        for w in pool:
            w.send(None)
        deadline = time.monotonic() + 10
        for w in pool:
            w.proc.join(max(0.0, deadline - time.monotonic()))
            w.kill()
            w.proc.join()
            w.conn.close()
    return killed


def _run_on_ray(todo, out, name, workers, address, options, finished, signals, say) -> bool:
    checkpoint_every, tensorboard = options
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", "ray is not installed; pip install 'drrql[ray]'") from None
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
    signals.install()  # after ray.init, which may set its own handlers
    stop_file = str((out / STOP_NAME).resolve())
    killed = False
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        pending = {
            remote.remote(
                spec, str(out.resolve()), name, checkpoint_every, None, stop_file, tensorboard
            ): spec
            for spec in todo
        }
        seen = 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    summary = ray.get(ref)
                except Exception as err:
                    summary = {"run_id": spec.run_id, "status": "failed", "error": _error_text(err)}
                finished(summary)
            if signals.count > seen:
                if seen == 0:
                    atomic_write(stop_file, "stop\n")
                    say(
                        f"interrupt: no new runs; asking {len(pending)} pending run(s) to save a "
                        "checkpoint and stop (again: end them at once)"
                    )
                if signals.count >= 2:
                    killed = True
                    for ref, spec in pending.items():
                        ray.cancel(ref, force=True)
                        finished({"run_id": spec.run_id, "status": "killed"})
                    break
                seen = signals.count
    finally:
        Path(stop_file).unlink(missing_ok=True)
        if started_here:
            ray.shutdown()
    return killed


def _cleanup(out: Path, experiment: Experiment) -> None:
    """Remove what this sweep's own writers may have left half-written: the temporary siblings
    of its run folders and checkpoints, the stop request, the live logs of finished runs, then
    ``checkpoints/`` and ``live/`` when empty. Nothing else is touched."""
    ids = [s.run_id for s in experiment.runs]
    runs = out / "runs"
    if runs.is_dir():
        for entry in runs.iterdir():
            if entry.name.startswith(".") and any(
                is_temp_of(entry.name, i) or _is_old_of(entry.name, i) for i in ids
            ):
                shutil.rmtree(entry, ignore_errors=True)
    checkpoints = out / "checkpoints"
    if checkpoints.is_dir():
        stems = [f"{i}.npz" for i in ids] + [f"{i}.prev.npz" for i in ids]
        for entry in checkpoints.iterdir():
            if entry.name.startswith(".") and any(is_temp_of(entry.name, s) for s in stems):
                entry.unlink(missing_ok=True)
        if not any(checkpoints.iterdir()):
            checkpoints.rmdir()
    live = out / "live"
    if live.is_dir():
        for i in ids:
            if (runs / i / "manifest.json").is_file() and (live / i).is_dir():
                (live / i / "evaluations.csv").unlink(missing_ok=True)
                for entry in (live / i).iterdir():
                    if is_temp_of(entry.name, "evaluations.csv"):
                        entry.unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    (live / i).rmdir()
        with contextlib.suppress(OSError):
            live.rmdir()
    (out / STOP_NAME).unlink(missing_ok=True)


def _is_old_of(name: str, run_id: str) -> bool:
    """Whether ``name`` is :func:`drrql.results.write_run`'s ``.<run_id>.old-<pid>``."""
    prefix = f".{run_id}.old-"
    return name.startswith(prefix) and name[len(prefix) :].isdigit()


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

"""Results as data: one tidy pandas row per (run, evaluation, policy), and the export of an
experiment to one CSV or Parquet file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..atomic import atomic_path, atomic_write
from .folders import Results, Run, folder_kind, load_results
from .run_folder import ResultsFolderError, live_path, read_live_evaluations

# --------------------------------------------------------------------------- results as data

#: The leading columns of :func:`load`'s table, in order (the config fields follow them).
TABLE_COLUMNS = (
    "experiment",
    "run_id",
    "label",
    "learner",
    "preset",
    "n_e",
    "seed",
    "finished",
    "episode",
    "policy",
    "return",
    "outcome",
    "length",
    "cycles",
    "tip_cells",
)
#: Config fields that the leading columns already hold (``learner``; ``episodes`` is ``n_e``).
_SHOWN_FIELDS = ("learner", "episodes")


def _cell_value(value: Any) -> Any:
    """A config value as one table cell: scalars as they are, lists (cells, edges) as JSON."""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value, separators=(",", ":"))
    return value


def run_rows(run: Run, experiment: str | None, finished: bool = True) -> list[dict[str, Any]]:
    """The table rows of one run: one per (evaluation, policy), see :func:`load`."""
    config = run.manifest.get("config", {})
    fields: dict[str, Any] = {}
    for section in ("task", "learner"):
        for name, value in sorted((config.get(section) or {}).items()):
            if name not in _SHOWN_FIELDS:
                fields[name] = _cell_value(value)
    tips = dict(run.tip_cells)
    base = {
        "experiment": experiment,
        "run_id": run.run_id,
        "label": run.label,
        "learner": run.learner,
        "preset": run.preset,
        "n_e": run.episodes,
        "seed": run.seed,
        "finished": finished,
    }
    return [
        {
            **base,
            "episode": row["episode"],
            "policy": row["policy"],
            "return": row["return"],
            "outcome": row["outcome"],
            "length": row["length"],
            "cycles": row["cycles"],
            "tip_cells": tips.get(row["episode"]),
            **fields,
        }
        for row in run.evaluations
    ]


def _live_runs(directory: Path, run_ids: tuple[str, ...]) -> list[Run]:
    """The runs of an experiment folder among ``run_ids`` that have a live log
    (``live/<run_id>/evaluations.csv``), read as far as they got (no tip cells)."""
    from ..experiment_file import RunSpec

    spec = json.loads((directory / "experiment.json").read_text(encoding="utf-8"))
    entries = {e["run_id"]: e for e in spec["runs"] if isinstance(e, dict) and "run_id" in e}
    out = []
    for run_id in run_ids:
        path = live_path(directory, run_id)
        if run_id not in entries or not path.is_file():
            continue
        try:
            run_spec = RunSpec(**entries[run_id])
            config = run_spec.config().to_dict()
            rows = read_live_evaluations(path)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ResultsFolderError(f"{path}: not a readable live log ({err})") from None
        manifest = {"config": json.loads(json.dumps(config)), "seed": run_spec.seed}
        out.append(
            Run(run_id, path.parent, manifest, rows, [], run_spec.label, run_spec.preset,
                run_spec.learner, run_spec.episodes, run_spec.seed)
        )  # fmt: skip
    return out


def load(path: Path | str, *, live: bool = False) -> Any:
    """A results folder as a tidy :class:`pandas.DataFrame`: one row per (run, evaluation
    episode, policy).

    ``path`` is an experiment folder (``drrql experiment --out``; every finished run, in the
    order ``experiment.json`` lists them) or a single run folder (``drrql train --out``). Every
    run is checked against its manifest first (:func:`verify_run`); a damaged one raises
    :class:`RunIntegrityError` naming the file, a folder that is neither raises
    :class:`ResultsFolderError`.

    Columns: ``experiment`` (the experiment's name; None for a single run), ``run_id``,
    ``label``, ``learner``, ``preset``, ``n_e`` (training episodes of the run), ``seed``, then
    one evaluation: ``episode`` (training episodes done before it), ``policy`` (round_robin,
    composed or joint), ``return`` (discounted, local clock), ``outcome`` (ok, goal or a
    violation), ``length``, ``cycles``, ``tip_cells`` (distinct tip cells at that point), then
    every task and learner field of the run's config by its name (``alpha``, ``slip``,
    ``max_segment`` …; cells and lists such as ``start`` as JSON text). Runs listed in
    ``experiment.json`` but not finished are left out and named in ``df.attrs["missing"]``.

    ``live=True`` (experiment folders): the runs still training, or stopped, are read too, as
    far as their live logs go (``live/<run_id>/evaluations.csv``, see :class:`LiveLog`), with
    ``finished`` False and no ``tip_cells``; their config is the one ``experiment.json``
    gives them. ``df.attrs["missing"]`` then names the runs with neither a folder nor a log.

    Example: ``load("runs/quick").groupby(["learner", "preset", "policy"])["return"].mean()``.
    """
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is a dependency
        raise ImportError("drrql.results.load needs pandas: pip install pandas") from None
    directory = Path(path)
    try:
        results = load_results(directory)
    except ResultsFolderError as err:
        if not (live and folder_kind(directory) == "experiment" and "no finished run" in str(err)):
            raise
        spec = json.loads((directory / "experiment.json").read_text(encoding="utf-8"))
        listed = tuple(e["run_id"] for e in spec["runs"])
        results = Results(directory, "experiment", str(spec.get("name", "")), "", (), listed)
    experiment = results.name if results.kind == "experiment" else None
    rows = [row for run in results.runs for row in run_rows(run, experiment)]
    missing = list(results.missing)
    if live and results.kind == "experiment":
        running = _live_runs(directory, results.missing)
        rows += [row for run in running for row in run_rows(run, experiment, finished=False)]
        missing = [m for m in missing if m not in {r.run_id for r in running}]
    frame = pd.DataFrame.from_records(rows)
    if frame.empty:
        frame = pd.DataFrame(columns=list(TABLE_COLUMNS))
    for column in ("n_e", "seed", "episode", "length", "cycles"):
        frame[column] = frame[column].astype("int64")
    frame["return"] = frame["return"].astype("float64")
    frame["tip_cells"] = frame["tip_cells"].astype("Int64")  # missing where none was recorded
    frame["finished"] = frame["finished"].astype("bool")
    frame.attrs["missing"] = missing
    frame.attrs["kind"] = results.kind
    return frame


#: The formats of :func:`export`.
EXPORT_FORMATS = ("csv", "parquet")


def export(
    path: Path | str, fmt: str = "csv", out: Path | str | None = None, *, frame: Any = None
) -> Path:
    """Write :func:`load`'s table of ``path`` as one file, atomically; returns its path.

    ``fmt``: ``csv`` or ``parquet`` (parquet needs pyarrow: ``pip install 'drrql[parquet]'``).
    ``out``: the file to write (default ``<path>/results.<fmt>``). ``frame``: the table, when
    already loaded.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format: {fmt!r} is not allowed; choose {' or '.join(EXPORT_FORMATS)}")
    if fmt == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ImportError(
                "--format parquet needs pyarrow, which is not installed: "
                "pip install 'drrql[parquet]' (or pip install pyarrow), or use --format csv"
            ) from None
    if frame is None:
        frame = load(path)
    target = Path(out) if out is not None else Path(path) / f"results.{fmt}"
    if fmt == "csv":
        atomic_write(target, frame.to_csv(index=False, lineterminator="\n"))
    else:
        with atomic_path(target) as tmp:
            frame.to_parquet(tmp, index=False)
    return target

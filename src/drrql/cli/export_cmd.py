"""``drrql export``: a results folder as one tidy table (CSV or Parquet)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import FORMATTER, CliError, path_text

_EXPORT_EPILOG = """\
examples:
  drrql export runs/quick                       runs/quick/results.csv
  drrql export runs/quick --format parquet      runs/quick/results.parquet (needs pyarrow)
  drrql export runs/a --out a.csv               a single run folder, to a file of your choice

One row per (run, evaluation episode, policy): experiment, run_id, label, learner, preset, n_e,
seed, finished, episode, policy, return, outcome, length, cycles, tip_cells, then every task and
learner field of the run's config. The same table in Python: drrql.results.load(DIR).
"""


def add_export_command(subparsers: Any) -> None:
    """Register ``drrql export``."""
    from ..results import EXPORT_FORMATS

    p = subparsers.add_parser(
        "export",
        help="write a results folder's evaluations as one table (results.csv / .parquet)",
        description="Write every finished run's evaluations of an experiment folder (or one run\n"
        "folder) as one tidy table, checked against the runs' manifests first.",
        epilog=_EXPORT_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "dir", metavar="DIR", type=path_text, help="an experiment folder or a run folder"
    )
    p.add_argument(
        "--format",
        choices=EXPORT_FORMATS,
        default="csv",
        help="csv (default) or parquet (needs pyarrow: pip install 'drrql[parquet]')",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        type=path_text,
        help="the file to write (default: DIR/results.csv or DIR/results.parquet)",
    )
    p.add_argument(
        "--live",
        action="store_true",
        help="also the runs still training (an experiment's live logs), as far as they got; "
        "column finished tells them apart",
    )
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Run ``drrql export``."""
    import os
    from pathlib import Path

    from ..atomic import writable_problem
    from ..results import ResultsFolderError, export, folder_kind, load

    directory = Path(args.dir)
    if folder_kind(directory) is None:
        raise CliError(
            f"DIR: {args.dir} is not an experiment folder (no experiment.json) nor a run "
            "folder (no manifest.json)"
        )
    out = Path(args.out) if args.out else directory / f"results.{args.format}"
    if out.is_dir():
        raise CliError(f"--out: {out} is a folder; give a file name")
    if args.out and out.suffix.lower() != f".{args.format}":
        raise CliError(f"--out: {out} does not end in .{args.format} (the --format written)")
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        raise CliError(f"--out: folder {os.path.dirname(os.path.abspath(out))} does not exist")
    problem = writable_problem(out)
    if problem:
        raise CliError(f"--out: {out} cannot be written: {problem}")
    try:
        frame = load(directory, live=args.live)
        written = export(directory, args.format, out, frame=frame)
    except ResultsFolderError as err:
        raise CliError(str(err)) from None
    except ImportError as err:
        raise CliError(f"--format: {err}") from None
    runs = frame["run_id"].nunique()
    print(f"wrote {written}: {len(frame):,} rows from {runs} run(s)")
    missing = frame.attrs.get("missing") or []
    if missing:
        print(f"{len(missing)} run(s) listed in experiment.json are not finished and left out")
    return 0

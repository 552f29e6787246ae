"""``drrql experiment``, ``reproduce``, ``plot``, ``report`` and ``transfer``: many runs, and what
is made of their files."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .common import (
    FORMATTER,
    CliError,
    bounded_int,
    check_out_folder,
    nonnegative_int,
    path_text,
    positive_int,
)

#: Most parallel workers of a sweep (see drrql.sweep.MAX_WORKERS).
_MAX_WORKERS = 1024

_EXPERIMENT_EPILOG = """\
examples:
  drrql experiment quick                         (24 small runs, seconds)
  drrql experiment exp1 --out runs/exp1 --workers 2
  drrql experiment my_sweep.toml --backend ray --address auto
  drrql reproduce --out runs/paper               (exp1 + exp2, each plotted and reported)

Shipped experiments: exp1, exp2, quick, ablations, beyond (see drrql/experiments/*.toml), and
transfer (the GEDS transfer study, the same as 'drrql transfer' with its defaults).
Rerunning a command skips finished runs, recomputes damaged ones (their files no longer match
the SHA-256 their manifest records) and resumes unfinished ones from their checkpoints.
Ctrl-C (or SIGTERM) once: no new runs start, the running ones save a checkpoint and stop
(exit status 130, 143 for SIGTERM); twice: they end at once. Either way a rerun resumes.
--out must be new, empty or this experiment's folder; one sweep at a time may use it.
"""


def _add_sweep_options(p: Any) -> None:
    p.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="process pool (default) or Ray"
    )
    p.add_argument(
        "--address",
        help="Ray cluster address (only with --backend ray; default: start a local instance)",
    )
    p.add_argument(
        "--workers",
        type=bounded_int(1, _MAX_WORKERS),
        help=f"parallel runs, 1 … {_MAX_WORKERS} (default: one per core)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=nonnegative_int,
        default=None,
        metavar="K",
        help="save each run's state every K episodes (0: never; default max(5000, n_e/20), "
        "at most one save a minute)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per run)")
    p.add_argument(
        "--tensorboard",
        metavar="LOGDIR",
        type=path_text,
        help="also log each run's evaluations for TensorBoard into LOGDIR/<run_id> "
        "(pip install 'drrql[tensorboard]')",
    )


def add_experiment_command(subparsers: Any) -> None:
    """``drrql experiment``: every (learner, preset, n_e, seed) run of an experiment."""
    p = subparsers.add_parser(
        "experiment",
        help="run an experiment (shipped name or TOML file) on a local pool or Ray",
        description="Run every (case, preset, n_e, seed) of an experiment; each run writes its own\n"
        "folder atomically under OUT/runs/.",
        epilog=_EXPERIMENT_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "experiment",
        metavar="NAME|FILE",
        type=path_text,
        help="exp1, exp2, quick, ablations, beyond or a TOML file",
    )
    p.add_argument("--out", metavar="DIR", type=path_text, help="output folder (default runs/NAME)")
    _add_sweep_options(p)
    p.set_defaults(func=cmd_experiment)


def _sweep(experiment_arg: str, out: str | None, args: argparse.Namespace):
    from pathlib import Path

    from ..experiment_file import load_experiment
    from ..sweep import run_experiment

    if args.address is not None and args.backend != "ray":
        raise CliError("--address: is for a Ray cluster; use it with --backend ray")
    experiment = load_experiment(experiment_arg)
    out_dir = Path(out or Path("runs") / experiment.name)
    t0 = time.perf_counter()
    run_experiment(
        experiment,
        out_dir,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        checkpoint_every=args.checkpoint_every,
        progress=False if args.no_progress else None,
        tensorboard=args.tensorboard,
    )
    seconds = time.perf_counter() - t0
    print(f"{experiment.name}: {len(experiment.runs)} runs in {out_dir} ({seconds:.0f} s)")
    return out_dir


def cmd_experiment(args: argparse.Namespace) -> int:
    if args.experiment == "transfer":  # the GEDS transfer study is not a sweep of grid runs
        from ..geds.experiment import markdown, run

        print(markdown(run(Path(args.out or "runs/transfer"), workers=args.workers or 2)))
        return 0
    _sweep(args.experiment, args.out, args)
    return 0


def add_reproduce_command(subparsers: Any) -> None:
    """``drrql reproduce``: the whole paper (Experiments 1 and 2), their figures and reports."""
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper: run exp1 and exp2, plot them, write their report.md",
        description="drrql experiment + drrql plot + drrql report for each experiment: by default\n"
        "exp1 and exp2 into OUT/exp1 and OUT/exp2 (OUT defaults to runs/paper).",
        epilog=_EXPERIMENT_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--experiment",
        metavar="NAME|FILE",
        type=path_text,
        help="only this experiment, into --out itself (default: exp1 and exp2)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        type=path_text,
        help="output folder (default runs/paper, or runs/NAME)",
    )
    _add_sweep_options(p)
    p.set_defaults(func=cmd_reproduce)


#: What ``drrql reproduce`` runs without --experiment: the paper's two experiments.
PAPER_EXPERIMENTS = ("exp1", "exp2")


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ..plots import make_figures
    from ..report import write_report

    if args.experiment is not None:
        targets = [(args.experiment, args.out)]
    else:
        root = Path(args.out or "runs/paper")
        targets = [(name, str(root / name)) for name in PAPER_EXPERIMENTS]
    t0 = time.perf_counter()
    for experiment, out in targets:
        out_dir = _sweep(experiment, out, args)
        for path in make_figures(out_dir):
            print(f"wrote {path}")
        print(f"wrote {write_report(out_dir)}")
    print(f"reproduce: {len(targets)} experiment(s) in {time.perf_counter() - t0:.0f} s")
    return 0


# --------------------------------------------------------------------------- plot, report

_PLOT_EPILOG = """\
examples:
  drrql plot runs/exp1            an experiment folder (experiment.json, runs/<run_id>/)
  drrql plot runs/drrql-msav-s0   a single 'drrql train --out' run folder

Writes DIR/figures/return.{png,svg} (greedy discounted return, paper Figs 4-5) and
DIR/figures/tip_cells.{png,svg} (tip cells, Figs 6-9): one panel per n_e, one line per
(label, preset, policy), the mean over seeds with a seeded 95% bootstrap band.
"""

_REPORT_EPILOG = """\
examples:
  drrql report runs/exp1
  drrql report runs/exp1 --search both     also the joint-step optimum (minutes on the paper task)

Writes DIR/report.md: the figures (drawn first when missing), the paper's claims beside the
measured numbers, one row per (label, preset, n_e, policy), and the environment. Search optima
are cached in DIR/optimum.json.
"""


def _results_dir(text: str):
    from pathlib import Path

    from ..results import folder_kind

    directory = Path(text)
    if folder_kind(directory) is None:
        raise CliError(
            f"{text}: not an experiment folder (no experiment.json) nor a run folder "
            "(no manifest.json)"
        )
    return directory


def add_plot_command(subparsers: Any) -> None:
    """``drrql plot``: the paper's figures from a results folder."""
    p = subparsers.add_parser(
        "plot",
        help="draw the return and tip-cell figures (PNG, SVG) of a results folder",
        description="Draw the paper's figures from the result files alone into DIR/figures/.",
        epilog=_PLOT_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "dir", metavar="DIR", type=path_text, help="an experiment folder or a run folder"
    )
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plots import make_figures
    from ..results import ResultsFolderError

    directory = _results_dir(args.dir)
    try:
        paths = make_figures(directory)
    except ResultsFolderError as err:
        raise CliError(str(err)) from None
    for path in paths:
        print(path)
    return 0


def add_report_command(subparsers: Any) -> None:
    """``drrql report``: report.md of a results folder."""
    from ..report import SEARCH_MODES

    p = subparsers.add_parser(
        "report",
        help="write report.md: figures, the paper's claims beside ours, environment",
        description="Write DIR/report.md from the result files alone (figures drawn when missing).",
        epilog=_REPORT_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "dir", metavar="DIR", type=path_text, help="an experiment folder or a run folder"
    )
    p.add_argument(
        "--search",
        choices=SEARCH_MODES,
        default="auto",
        help="optimum by search: auto (default: round-robin always, joint only where a "
        "composed/joint greedy policy reached the goal), both, round-robin, none",
    )
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from ..plots import figure_paths, make_figures
    from ..report import write_report
    from ..results import ResultsFolderError

    directory = _results_dir(args.dir)
    try:
        if not all(path.is_file() for path in figure_paths(directory)):
            for path in make_figures(directory):
                print(path)
        print(write_report(directory, search=args.search))
    except ResultsFolderError as err:
        raise CliError(str(err)) from None
    return 0


# --------------------------------------------------------------------------- transfer


def add_transfer_command(subparsers: Any) -> None:
    """``drrql transfer``: learning on the GEDS hose from scratch vs from grid tables (docs/spec.md §4.8)."""
    p = subparsers.add_parser(
        "transfer",
        help="the transfer experiment: GEDS hose from scratch vs from grid-trained tables",
        description="For each seed: a grid run of the grid learner (authors-code preset), then GEDS\n"
        "runs from that run's tables and vetoes (the transfer budget) and from scratch (longer,\n"
        "also read at equal wall time); writes transfer.json and transfer.md.",
        formatter_class=FORMATTER,
    )
    p.add_argument("--out", required=True, type=path_text, metavar="DIR", help="output folder")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds 0 … K−1 (default 3)")
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=150,
        help="GEDS episodes per transfer run (default 150)",
    )
    p.add_argument(
        "--grid-episodes", type=positive_int, default=6000, help="grid episodes (default 6000)"
    )
    p.add_argument(
        "--eval-every", type=positive_int, default=15, help="GEDS evaluation spacing (default 15)"
    )
    p.add_argument("--workers", type=positive_int, default=2, help="parallel GEDS runs (default 2)")
    from ..config import PRESETS
    from ..geds.transfer import GEDS_LEARNERS

    p.add_argument(
        "--grid-learner",
        choices=GEDS_LEARNERS,
        default="drrql-msav",
        help="learner of the grid runs and the GEDS runs (default drrql-msav)",
    )
    p.add_argument(
        "--grid-preset",
        choices=sorted(PRESETS),
        default="authors-code",
        help="(default authors-code)",
    )
    p.add_argument(
        "--scratch-episodes",
        type=positive_int,
        default=10_000,
        help="GEDS episodes from scratch (default 10000)",
    )
    p.add_argument(
        "--scratch-eval-every",
        type=positive_int,
        default=100,
        help="evaluation spacing from scratch (default 100)",
    )
    p.set_defaults(func=cmd_transfer)


def cmd_transfer(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..geds.experiment import markdown, run

    check_out_folder(args.out)

    data = run(
        Path(args.out), args.seeds, args.episodes, args.grid_episodes, args.eval_every,
        args.workers, grid_learner=args.grid_learner, grid_preset=args.grid_preset,
        scratch_episodes=args.scratch_episodes, scratch_eval_every=args.scratch_eval_every,
    )  # fmt: skip
    print(markdown(data))
    return 0

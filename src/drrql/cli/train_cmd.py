"""``drrql train``: one learner, one seed, one run folder."""

from __future__ import annotations

import argparse
import time
from typing import Any

from .common import (
    FORMATTER,
    MAX_SEED,
    CliError,
    bounded_int,
    check_out_folder,
    parse_overrides,
    path_text,
    positive_int,
)
from .team_cmd import add_team_options, cmd_train_team, refuse_team_options_inline

_TRAIN_EPILOG = """\
examples:
  drrql train --episodes 10000 --seed 0 --out runs/drrql-msav-s0
  drrql train --learner drrql --preset authors-code --episodes 2000 --out runs/a
  drrql train --out runs/b alpha=0.2 lam=0.9 check_crossing=False
  drrql train --config my.toml --out runs/c       (flat keys or [task]/[learner] tables)

Fields (task and learner alike) are set as FIELD=VALUE after the options; see
drrql.config.LearnerConfig and drrql.HoseTask for every field and its default.
"""


def run_config_from_args(args: argparse.Namespace):
    """The RunConfig of --layout, --config, --preset, --learner, --episodes and FIELD=VALUE
    overrides (later ones win)."""
    from ..config import RunConfig, read_toml_overrides
    from ..layouts import layout_fields

    flat: dict[str, Any] = layout_fields(args.layout) if args.layout else {}
    preset = None
    if args.config:
        fields, preset = read_toml_overrides(args.config)
        flat.update(fields)
    preset = args.preset or preset or "paper"
    flat.update(parse_overrides(args.overrides))
    if args.learner is not None:
        flat["learner"] = args.learner
    if args.episodes is not None:
        flat["episodes"] = args.episodes
    return RunConfig.from_overrides(flat, preset=preset)


def add_train_command(subparsers: Any) -> None:
    """``drrql train``: one learner, one seed, results on disk."""
    from ..config import PRESETS
    from ..layouts import layout_names
    from ..learners import registry

    p = subparsers.add_parser(
        "train",
        help="train one learner on one seed and write its run folder",
        description="Train one learner with the paper's protocol and write manifest.json,\n"
        "evaluations.csv, tip_cells.csv and tables.npz into --out (atomically). While it\n"
        "trains, --out/evaluations.csv grows by the evaluations done so far (a live log; the\n"
        "run counts as finished only once manifest.json is there).",
        epilog=_TRAIN_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--learner",
        metavar="NAME",
        help="the learner (default drrql-msav): " + ", ".join(registry.learner_names()),
    )
    p.add_argument("--episodes", type=positive_int, help="n_e, training episodes (default 10000)")
    p.add_argument(
        "--seed", type=bounded_int(0, MAX_SEED), default=0, help="random seed, ≥ 0 (default 0)"
    )
    p.add_argument(
        "--preset", choices=sorted(PRESETS), help="named settings bundle (default paper)"
    )
    p.add_argument(
        "--layout",
        metavar="NAME",
        help="start from a shipped task: " + ", ".join(layout_names()),
    )
    p.add_argument(
        "--config", metavar="FILE.toml", type=path_text, help="read fields from a TOML file first"
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", type=path_text, help="run folder to write"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing non-empty --out (only a 'drrql train' run folder)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--tensorboard",
        metavar="LOGDIR",
        type=path_text,
        help="also log every evaluation point for TensorBoard (return, goal rate, length per "
        "policy; tip cells) into LOGDIR; needs pip install 'drrql[tensorboard]'",
    )
    p.add_argument(
        "--task",
        choices=("grid", "geds"),
        default="grid",
        help="grid (line-segment hose, default) or geds (the GEDS spline hose, compiled loop)",
    )
    p.add_argument(
        "--init-from",
        metavar="DIR",
        type=path_text,
        help="geds: start from a grid run folder's tables and vetoes",
    )
    add_team_options(p)
    p.add_argument(
        "overrides", nargs="*", metavar="FIELD=VALUE", help="set any task or learner field"
    )
    p.set_defaults(func=cmd_train)


def check_train_out(out: Any, overwrite: bool) -> None:
    """Refuse, before any training, an ``--out`` that could not or must not be written: a file,
    the current folder or one above it, a non-empty folder without ``--overwrite``, a folder that
    is not a ``drrql train`` run folder even with it, or a place this process cannot write."""
    import os
    from pathlib import Path

    from ..results import not_a_train_run, unfinished_run

    out = Path(out)
    check_out_folder(out)
    here = Path.cwd().resolve()
    target = Path(os.path.abspath(out))
    if target == here or target in here.parents or out.resolve() in (here, *here.parents):
        raise CliError(f"--out: {out} is the current folder or holds it; choose a new folder")
    if out.is_dir() and any(out.iterdir()) and not unfinished_run(out):
        if not overwrite:
            raise CliError(f"--out: {out} exists and is not empty (use --overwrite to replace it)")
        reason = not_a_train_run(out)
        if reason:
            raise CliError(f"--out: refusing to replace {out}: {reason}")


def cmd_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..protocol import train
    from ..results import LiveLog, unfinished_run, write_run
    from ..tblog import chain

    config = run_config_from_args(args)
    out = Path(args.out)
    check_train_out(out, args.overwrite)
    board = None
    if getattr(args, "tensorboard", None):
        if getattr(args, "task", "grid") == "geds":
            raise CliError("--tensorboard: grid runs only (not with --task geds)")
        from ..tblog import TensorBoardLog

        try:
            board = TensorBoardLog(args.tensorboard)
        except ImportError as err:
            raise CliError(str(err)) from None
    # an empty folder, or a stopped run's, is written over (a finished run only with --overwrite)
    fresh = not out.exists() or not any(out.iterdir()) or unfinished_run(out)
    agents = getattr(args, "agents", "inline")
    if getattr(args, "task", "grid") == "geds":
        if agents != "inline":
            raise CliError(f"--agents {agents}: grid runs only (not with --task geds)")
        return _cmd_train_geds(args, config, out, fresh)
    if getattr(args, "init_from", None):
        raise CliError("--init-from needs --task geds")
    if agents != "inline":
        if board is not None:
            raise CliError(f"--tensorboard: inline runs only (not with --agents {agents})")
        return cmd_train_team(args, config, out, fresh)
    refuse_team_options_inline(args)
    # the live log: OUT/evaluations.csv while training, unless OUT holds a finished run until the
    # new one replaces it (then the log would break the old one)
    live = LiveLog(out / "evaluations.csv") if fresh else None
    created = not out.exists()
    t0 = time.perf_counter()
    try:
        result = train(
            config,
            args.seed,
            progress=None if not args.no_progress else False,
            on_evaluation=chain(live, board),
        )
        write_run(out, result, time.perf_counter() - t0, overwrite=args.overwrite or fresh)
    except KeyboardInterrupt as err:
        if live is not None and created:
            live.remove()  # the file and the folder it made
        elif live is not None:
            live.path.unlink(missing_ok=True)
        raise TrainInterrupted(f"interrupted; nothing was written to {out}", err) from None
    finally:
        if board is not None:
            board.close()
    rr = result.first_goal("round_robin") or result.first_goal("joint")
    reached = (
        f"greedy policy first reached the goal at episode {rr.episode}"
        if rr
        else "greedy policy never reached the goal"
    )
    print(
        f"wrote {out}: {config.learner.learner}, seed {args.seed}, {config.learner.episodes} episodes, "
        f"{result.local_moves:,} local moves in {result.train_seconds:.1f} s "
        f"(+{result.compile_seconds:.1f} s compile); {reached}; "
        f"tip cells {result.tip_cells_final} after {config.learner.episodes} episodes"
    )
    return 0


class TrainInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during ``drrql train``: its message is the one line printed; ``cause``
    is the interruption it stands for (its exit status is the signal's)."""

    def __init__(self, message: str, cause: KeyboardInterrupt) -> None:
        super().__init__(message)
        self.cause = cause


def _cmd_train_geds(args: argparse.Namespace, config: Any, out: Any, fresh: bool) -> int:
    """``drrql train --task geds``: learn on the GEDS hose (optionally from a grid run)."""
    from pathlib import Path

    from ..geds.transfer import train_on_geds
    from ..results import RunIntegrityError, verify_run, write_run

    if args.init_from:
        if not (Path(args.init_from) / "tables.npz").is_file():
            raise CliError(
                f"--init-from: {args.init_from} has no tables.npz (not a grid run folder)"
            )
        try:
            verify_run(args.init_from)
        except RunIntegrityError as err:
            raise CliError(f"--init-from: {err}") from None
    try:
        result = train_on_geds(config, args.seed, init_from=args.init_from)
    except ValueError as err:
        raise CliError(str(err)) from None
    extra = {
        "task_model": "geds",
        **{k: v for k, v in result.summary().items() if k != "evaluations"},
    }
    write_run(out, result, result.wall_seconds, overwrite=args.overwrite or fresh, extra=extra)
    first = result.first_goal_episode
    print(
        f"wrote {out}: GEDS, seed {args.seed}, {config.learner.episodes} episodes"
        + (f" from {args.init_from}" if args.init_from else " from scratch")
        + f", {result.local_moves:,} local moves in {result.wall_seconds:.1f} s; greedy policy "
        + (
            f"first reached the goal at episode {first}"
            if first is not None
            else "never reached the goal"
        )
        + f"; relearned vetoes {result.relearned_vetoes}"
    )
    return 0

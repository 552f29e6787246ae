"""``drrql train``: one learner, one seed, one run folder."""

from __future__ import annotations

import argparse
import time
from typing import Any

from .common import FORMATTER, CliError, nonnegative_int, parse_overrides, positive_int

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
    """The RunConfig of --config, --preset, --learner, --episodes and FIELD=VALUE overrides."""
    from ..config import RunConfig, read_toml_overrides

    flat: dict[str, Any] = {}
    preset = None
    if args.config:
        flat, preset = read_toml_overrides(args.config)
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
    from ..learners import registry

    p = subparsers.add_parser(
        "train",
        help="train one learner on one seed and write its run folder",
        description="Train one learner with the paper's protocol and write manifest.json,\n"
        "evaluations.csv, tip_cells.csv and tables.npz into --out (atomically).",
        epilog=_TRAIN_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--learner",
        metavar="NAME",
        help="the learner (default drrql-msav): " + ", ".join(registry.learner_names()),
    )
    p.add_argument("--episodes", type=positive_int, help="n_e, training episodes (default 10000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--preset", choices=sorted(PRESETS), help="named settings bundle (default paper)"
    )
    p.add_argument("--config", metavar="FILE.toml", help="read fields from a TOML file first")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--task",
        choices=("grid", "geds"),
        default="grid",
        help="grid (line-segment hose, default) or geds (the GEDS spline hose, Python-driven)",
    )
    p.add_argument(
        "--init-from", metavar="DIR", help="geds: start from a grid run folder's tables and vetoes"
    )
    p.add_argument(
        "overrides", nargs="*", metavar="FIELD=VALUE", help="set any task or learner field"
    )
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..protocol import train
    from ..results import check_out_dir, write_run

    config = run_config_from_args(args)
    out = Path(args.out)
    try:
        check_out_dir(out, args.overwrite)
    except FileExistsError as err:
        raise CliError(str(err)) from None
    if getattr(args, "task", "grid") == "geds":
        return _cmd_train_geds(args, config, out)
    if getattr(args, "init_from", None):
        raise CliError("--init-from needs --task geds")
    t0 = time.perf_counter()
    result = train(config, args.seed, progress=None if not args.no_progress else False)
    write_run(out, result, time.perf_counter() - t0, overwrite=args.overwrite)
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
        f"tip cells {result.tip_cells[-1][1] if result.tip_cells else 0}"
    )
    return 0


def _cmd_train_geds(args: argparse.Namespace, config: Any, out: Any) -> int:
    """``drrql train --task geds``: learn on the GEDS hose (optionally from a grid run)."""
    from pathlib import Path

    from ..geds.transfer import train_on_geds
    from ..results import write_run

    if args.init_from and not (Path(args.init_from) / "tables.npz").is_file():
        raise CliError(f"--init-from: {args.init_from} has no tables.npz (not a grid run folder)")
    try:
        result = train_on_geds(config, args.seed, init_from=args.init_from)
    except ValueError as err:
        raise CliError(str(err)) from None
    extra = {
        "task_model": "geds",
        **{k: v for k, v in result.summary().items() if k != "evaluations"},
    }
    write_run(out, result, result.wall_seconds, overwrite=args.overwrite, extra=extra)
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

"""``drrql deploy RUN_DIR --out DIR``: a trained run's composed policy, one process per robot."""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    FORMATTER,
    CliError,
    check_out_folder,
    nonnegative_int,
    path_text,
    positive_int,
)

_EPILOG = """\
examples:
  drrql deploy runs/drrql-msav-s0 --out deploy/s0
  drrql deploy runs/a --out deploy/a --agents ray --max-steps 60

Writes DIR/episode.gif (the episode), DIR/messages.csv (every message: time, sender, receiver,
kind, episode, step, bytes) and DIR/deploy.json (outcome, joint steps, messages by kind).
"""


def add_deploy_command(subparsers: Any) -> None:
    """``drrql deploy``: play a run's composed joint policy by messages only."""
    p = subparsers.add_parser(
        "deploy",
        help="play a trained run's composed policy with one process per robot",
        description="Start one process per robot (and one for the environment), give each robot\n"
        "its own part of RUN_DIR's tables, and play one episode of the composed joint policy\n"
        "(Eq. 15), composed by messages between the robots only.",
        epilog=_EPILOG,
        formatter_class=FORMATTER,
    )
    p.add_argument("run_dir", metavar="RUN_DIR", type=path_text, help="a drrql train run folder")
    p.add_argument("--out", required=True, metavar="DIR", type=path_text, help="folder to write")
    p.add_argument(
        "--agents", choices=("processes", "ray"), default="processes", help="default processes"
    )
    p.add_argument("--address", metavar="ADDR", help="ray: a running cluster's address")
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        help="slip noise seed, ≥ 0 (default: the run's seed); unused without slip",
    )
    p.add_argument(
        "--max-steps",
        type=positive_int,
        help="joint steps at most (default: the run's eval_cycles)",
    )
    p.set_defaults(func=cmd_deploy)


def cmd_deploy(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..distributed import DistributedError
    from ..distributed.deploy import deploy
    from ..errors import ConfigError
    from ..results import RunIntegrityError

    if Path(args.out).resolve() == Path(args.run_dir).resolve():
        raise CliError("--out: is RUN_DIR itself; name another folder")
    check_out_folder(args.out)
    try:
        summary = deploy(
            args.run_dir, args.out, agents=args.agents, address=args.address, seed=args.seed,
            max_steps=args.max_steps,
        )  # fmt: skip
    except (RunIntegrityError, ConfigError, DistributedError) as err:
        raise CliError(f"{args.run_dir}: {err}") from None
    print(
        f"wrote {args.out}: {summary['outcome']} after {summary['joint_steps']} joint steps, "
        f"{sum(summary['messages'].values())} messages "
        f"({summary['compose_per_joint_action']} compose messages per joint action)"
    )
    return 0

"""``drrql train --agents processes|ray``: the run trained by one process per robot.

The run folder is the inline run's, byte for byte in tables.npz, evaluations.csv and
tip_cells.csv; the manifest adds ``agents``, ``messages``, ``agreed_order`` and ``agreement``
(docs/distributed.md). The run checkpoints every ``--checkpoint-every`` episodes beside
``--out`` (``.NAME.checkpoint.npz``; each robot's own files in ``.NAME.robots/``): a robot that
fails stops the run with its checkpoint kept, and the same command resumes it; with
``--restart`` the failed robot is replaced from its own checkpoint and the run goes on.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path
from typing import Any

from .common import CliError, positive_int

#: A robot silent this long is failed, by default.
ROBOT_TIMEOUT = 2.0


def add_team_options(p: argparse.ArgumentParser) -> None:
    """The options of ``drrql train`` that choose and tune the robots' processes."""
    p.add_argument(
        "--agents",
        choices=("inline", "processes", "ray"),
        default="inline",
        help="inline (one process, default), processes (one OS process per robot and one for "
        "the environment) or ray (the robots as Ray actors)",
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="ray: a running Ray cluster's address (default: a local Ray instance)",
    )
    p.add_argument(
        "--restart",
        action="store_true",
        help="processes/ray: replace a failed robot from its own checkpoint and go on "
        "(default: stop with its checkpoint kept)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=positive_int,
        metavar="K",
        help="processes/ray: checkpoint every K episodes (default: every evaluation point)",
    )
    p.add_argument(
        "--robot-timeout",
        type=float,
        default=ROBOT_TIMEOUT,
        metavar="SECONDS",
        help="processes/ray: a robot silent this long is failed (default 2)",
    )


#: The shortest ``--robot-timeout``: several of the robots' heartbeats (every 0.1 s), so that a
#: healthy robot is never failed for one late beat.
MIN_ROBOT_TIMEOUT = 0.5


def refuse_team_options_inline(args: argparse.Namespace) -> None:
    """The options that tune the robots' processes, given to a run that has none."""
    given = [
        option
        for option, value in (
            ("--address", getattr(args, "address", None)),
            ("--restart", getattr(args, "restart", False)),
            ("--checkpoint-every", getattr(args, "checkpoint_every", None)),
            ("--robot-timeout", getattr(args, "robot_timeout", ROBOT_TIMEOUT) != ROBOT_TIMEOUT),
        )
        if value
    ]
    if given:
        raise CliError(f"{given[0]}: needs --agents processes or ray (this run is inline)")


def cmd_train_team(args: argparse.Namespace, config: Any, out: Path, fresh: bool) -> int:
    """Train with one process (or Ray actor) per robot and write the run folder (over ``out``'s
    files when ``fresh``: an empty folder or a stopped run's, as the inline run does)."""
    from ..distributed import DistributedError, check_distributable, train_distributed
    from ..errors import ConfigError
    from ..results import write_run

    try:
        check_distributable(config)
    except ConfigError as err:
        raise CliError(str(err)) from None
    if args.address and args.agents != "ray":
        raise CliError("--address needs --agents ray")
    if not MIN_ROBOT_TIMEOUT <= args.robot_timeout <= 3600:
        raise CliError(
            f"--robot-timeout: {args.robot_timeout} is not in {MIN_ROBOT_TIMEOUT} … 3600 seconds"
        )
    checkpoint = out.parent / f".{out.name}.checkpoint.npz"
    workdir = out.parent / f".{out.name}.robots"
    every = args.checkpoint_every or config.learner.eval_every
    t0 = time.perf_counter()
    try:
        result, extra = train_distributed(
            config, args.seed, agents=args.agents, address=args.address, restart=args.restart,
            workdir=workdir, timeout=args.robot_timeout, checkpoint=checkpoint,
            checkpoint_every=every, progress=None if not args.no_progress else False,
        )  # fmt: skip
    except DistributedError as err:  # a robot, or the environment, or the team's start
        kept = f"; run the same command to resume from {checkpoint}" if checkpoint.exists() else ""
        raise CliError(f"{err}{kept}") from None
    write_run(out, result, time.perf_counter() - t0, overwrite=args.overwrite or fresh, extra=extra)
    from ..protocol import remove_checkpoint

    remove_checkpoint(checkpoint)
    shutil.rmtree(workdir, ignore_errors=True)
    training = extra["messages"].get("training", {})
    print(
        f"wrote {out}: {config.learner.learner}, seed {args.seed}, {args.agents} "
        f"({config.task.n_robots} robots, order {' '.join(extra['agreed_order'])}), "
        f"{result.local_moves:,} local moves in {result.train_seconds:.1f} s; "
        f"{training.get('robot_to_robot_per_local_move', 0)} robot-to-robot messages per local move"
    )
    return 0

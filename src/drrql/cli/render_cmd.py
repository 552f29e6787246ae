"""``drrql render``: a configuration as a PNG, or an episode as a GIF."""

from __future__ import annotations

import argparse
import os
from typing import Any

from .common import (
    FORMATTER,
    MAX_SEED,
    MAX_STEPS,
    CliError,
    bounded_float,
    bounded_int,
    build_task,
    parse_actions,
    parse_positions,
    path_text,
)

#: GIF frame rates: a frame lasts 10 ms … 100 s (GIF delays are whole centiseconds).
FPS_RANGE = (0.01, 100.0)

_RENDER_EPILOG = """\
examples:
  drrql render --out start.png
      the paper's start configuration
  drrql render --positions "1,3;3,0;2,4;2,6" --out stretched.png
      one configuration; a violated rule is highlighted in red
  drrql render --actions "0,2,0,0" --out step.png
      the state after one joint move (here the R2-R3 segment is overstretched)
  drrql render --mode round_robin --actions "up;right;none;left;down" --out rr.gif
      an animation of round-robin moves (robot t mod N moves at local step t)
  drrql render --random 200 --seed 3 --mode round_robin --fps 6 --out random.gif
      uniformly random play until the first terminal move (or 200 moves)
  drrql render --map tiny.txt --set max_segment=2.0 --random 50 --out tiny.gif
      a task from an ASCII map (S source, 1-9 robots, G goal, . free; top row = largest y)
  drrql render --set "start=[(1,0),(2,0)]" --set goal="(-2,0)" --set half_width=3 --out two.png
  drrql render --policy runs/a --out ep.gif
      the greedy episode of a trained run (its task; D-RR-QL runs play round-robin moves,
      joint learners joint steps; capped at the run's eval_cycles, as its evaluations were)

actions: 0 up (y+1), 1 right (x+1), 2 down (y-1), 3 left (x-1), 4 none; names and first letters
(u r d l n) work too. An animation stops at the first terminal move (goal or a violation), which
its last frame shows highlighted.
"""


def add_render_command(subparsers: Any) -> None:
    """Register ``drrql render``."""
    from ..task import task_fields

    p = subparsers.add_parser(
        "render",
        help="draw a configuration (.png) or animate an episode (.gif)",
        description=(
            "Draw one configuration of the hose task as a PNG (the start, --positions, or the\n"
            "state after the actions), or animate an episode as a GIF, one frame per move."
        ),
        epilog=_RENDER_EPILOG,
        formatter_class=FORMATTER,
    )
    task = p.add_argument_group("task")
    task.add_argument(
        "--map",
        metavar="FILE",
        type=path_text,
        help="an ASCII map of the task (default: the paper's)",
    )
    task.add_argument(
        "--set",
        metavar="FIELD=VALUE",
        action="append",
        default=[],
        help="set a HoseTask field (a Python literal, else a string); repeatable. Fields: "
        + ", ".join(task_fields()),
    )
    play = p.add_argument_group("what to draw")
    play.add_argument(
        "--positions",
        metavar='"x,y;x,y;..."',
        help="robot cells R1…RN (default: the task's start); the actions start from them",
    )
    which = play.add_mutually_exclusive_group()
    which.add_argument(
        "--actions",
        metavar='"a,a,a,a;..."',
        help="joint mode: one vector of N actions per step, steps separated by ';'; "
        "round_robin mode: one action per local step ('a;a;a')",
    )
    which.add_argument(
        "--policy",
        metavar="RUN_DIR",
        type=path_text,
        help="the greedy episode of a trained run folder (drrql.load_policy); the task is the "
        "run's, so no --map, --set, --positions or --mode",
    )
    which.add_argument(
        "--random",
        metavar="STEPS",
        type=bounded_int(0, MAX_STEPS),
        help=f"STEPS uniformly random moves, 0 … {MAX_STEPS:,} (see --seed)",
    )
    play.add_argument(
        "--seed",
        type=bounded_int(0, MAX_SEED),
        help="seed of --random, or of the slip noise with --policy, ≥ 0 (default 0)",
    )
    play.add_argument(
        "--mode",
        choices=("joint", "round_robin"),
        help="joint moves (all robots at once) or round-robin local moves (default: joint)",
    )
    out = p.add_argument_group("output")
    out.add_argument(
        "--out",
        metavar="PATH",
        type=path_text,
        required=True,
        help="the file to write: .png (a picture) or .gif",
    )
    out.add_argument(
        "--fps",
        type=bounded_float(*FPS_RANGE),
        default=4.0,
        help=f"GIF frames per second, {FPS_RANGE[0]:g} … {FPS_RANGE[1]:g} (default: 4)",
    )
    out.add_argument("--title", help="a title line above the outcome")
    p.set_defaults(func=cmd_render)


def cmd_render(args: argparse.Namespace) -> int:
    """Run ``drrql render``."""
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".png", ".gif"):
        raise CliError(f"--out: extension {ext or '(none)'!r} is not allowed; use .png or .gif")
    directory = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(directory):
        raise CliError(f"--out: directory {directory!r} does not exist")
    if os.path.isdir(args.out):
        raise CliError(f"--out: {args.out!r} is a directory")
    if not os.access(directory, os.W_OK):
        raise CliError(f"--out: directory {directory!r} is not writable")
    if args.seed is not None and args.random is None and args.policy is None:
        raise CliError("--seed: only with --random or --policy")
    if args.policy is not None:
        return _render_policy(args, ext)
    if args.mode is None:
        args.mode = "joint"

    from .. import render

    task = build_task(args.map, args.set)
    start = None if args.positions is None else parse_positions(args.positions, task.n_robots)
    if args.actions is not None:
        actions = parse_actions(args.actions, args.mode, task.n_robots)
    elif args.random is not None:
        actions = render.random_actions(task, args.random, args.seed or 0, args.mode)
    else:
        actions = None

    frames: list[render.Frame]
    if actions is None:  # one configuration
        if start is None:
            frames = [(task.start_positions, None)]
            violations: tuple[str, ...] = ()
        else:
            try:
                violations = render.static_violations(task, start)
            except ValueError as err:
                raise CliError(f"--positions: {err}") from None
            frames = [(render.as_positions(task, start), None)]
    else:
        for i, cell in enumerate(start or ()):
            if not task.in_grid(cell):
                raise CliError(
                    f"--positions: cell {i + 1} {cell} is off the grid; actions must start on it"
                )
        try:
            frames = render.episode_frames(task, actions, mode=args.mode, start=start)
        except ValueError as err:
            raise CliError(f"--actions: {err}") from None
        violations = ()

    last_pos, last = frames[-1]
    moves = len(frames) - 1
    if last is not None:
        violations = last.violations
    outcome = render.outcome_text(task, last_pos, violations)
    if ext == ".png":
        if actions is None:
            heading = "start" if start is None else "positions"
        else:
            heading = render.frame_title(task, frames, moves, args.mode)
        if args.title:
            heading = f"{args.title} · {heading}"
        render.save_png(
            task,
            args.out,
            last_pos,
            violations,
            title=heading,
            previous=frames[-2][0] if moves else None,
        )
        print(f"wrote {args.out}: after {moves} move(s), {outcome}")
    else:
        render.save_gif(task, frames, args.out, fps=args.fps, title=args.title, mode=args.mode)
        print(f"wrote {args.out}: {len(frames)} frame(s), {moves} move(s), {outcome}")
    return 0


def _render_policy(args: argparse.Namespace, ext: str) -> int:
    """``drrql render --policy RUN_DIR``: the run's greedy episode."""
    from .. import render
    from ..policy import PolicyError, load_policy
    from ..results import RunIntegrityError

    given = [
        opt
        for opt, value in (
            ("--map", args.map),
            ("--set", args.set),
            ("--positions", args.positions),
            ("--mode", args.mode),
        )
        if value
    ]
    if given:
        raise CliError(f"{given[0]}: not with --policy (the task and the game are the run's)")
    try:
        policy = load_policy(args.policy)
    except (PolicyError, RunIntegrityError) as err:
        raise CliError(f"--policy: {err}") from None
    rollout = policy.rollout(seed=args.seed or 0, max_cycles=policy.config.learner.eval_cycles)
    task, mode = policy.task, policy.game
    frames = render.episode_frames(task, rollout.executed, mode=mode)
    seed = policy.manifest.get("seed")
    heading = args.title or f"{policy.learner_name} seed {seed} · greedy"
    last_pos, last = frames[-1]
    outcome = render.outcome_text(task, last_pos, last.violations if last is not None else ())
    if ext == ".png":
        render.save_png(
            task,
            args.out,
            last_pos,
            last.violations if last is not None else (),
            title=f"{heading} · {render.frame_title(task, frames, len(frames) - 1, mode)}",
            previous=frames[-2][0] if len(frames) > 1 else None,
        )
    else:
        render.save_gif(task, frames, args.out, fps=args.fps, title=heading, mode=mode)
    print(
        f"wrote {args.out}: {policy.learner_name} greedy episode, {rollout.length} move(s), "
        f"{outcome}, return {rollout.ret:.4g}"
    )
    return 0

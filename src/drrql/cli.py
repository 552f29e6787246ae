"""The ``drrql`` command line.

One function per subcommand registers its parser on the subparsers (``add_*_command``) and sets
``func`` to the function that runs it; :data:`SUBCOMMANDS` lists the registrars, so a new
subcommand is one ``add_*_command`` function appended there. A command function takes the parsed
arguments and returns the exit status; it raises :class:`CliError` (or :class:`drrql.ConfigError`)
for a bad argument, which :func:`main` prints as one line on stderr and turns into exit status 2.

Heavy modules (matplotlib, the learners) are imported inside the command functions, so that
``drrql --help`` stays quick.
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .constants import ACTION_NAMES, N_ACTIONS
from .errors import ConfigError

PROG = "drrql"


class CliError(ValueError):
    """A bad command-line argument; the message names the option (or field) at fault."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


_Formatter = argparse.RawDescriptionHelpFormatter


# --------------------------------------------------------------------------- shared parsing


def parse_value(text: str) -> Any:
    """A ``--set`` value: a Python literal (``3.0``, ``[(1,0),(2,0)]``, ``None``, ``True``), else
    the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """``field=value`` pairs of HoseTask fields (the last one wins for a repeated field)."""
    from .task import task_fields

    allowed = task_fields()
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise CliError(f"--set: {item!r} is not allowed; expected field=value")
        if name not in allowed:
            raise CliError(f"--set {name}: unknown field; allowed: {', '.join(allowed)}")
        out[name] = parse_value(value.strip())
    return out


def build_task(map_file: str | None, sets: Sequence[str] | None):
    """The HoseTask of ``--map FILE`` (an ASCII map) and ``--set field=value`` options."""
    from .task import HoseTask

    fields = parse_sets(sets)
    try:
        if map_file is None:
            return HoseTask(**fields)
        try:
            with open(map_file, encoding="utf-8") as fh:
                text = fh.read()
        except OSError as err:
            raise CliError(f"--map: cannot read {map_file!r}: {err.strerror or err}") from None
        return HoseTask.from_map(text, **fields)
    except ConfigError as err:
        where = f"--map {map_file}: " if err.field == "map" else "--set "
        raise CliError(f"{where}{err}") from None


def _int(text: str, option: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise CliError(f"{option}: {text.strip()!r} is not an integer") from None


def parse_positions(text: str, n_robots: int) -> list[tuple[int, int]]:
    """``"x,y;x,y;…"``: one cell per robot, in hose order."""
    cells = [c for c in text.replace(" ", "").split(";") if c]
    if len(cells) != n_robots:
        raise CliError(
            f"--positions: {len(cells)} cells given; expected {n_robots} (one per robot, 'x,y;x,y')"
        )
    out = []
    for i, cell in enumerate(cells):
        parts = cell.split(",")
        if len(parts) != 2:
            raise CliError(f"--positions: cell {i + 1} {cell!r} is not 'x,y'")
        out.append((_int(parts[0], "--positions"), _int(parts[1], "--positions")))
    return out


_ACTION_WORDS = {name: i for i, name in enumerate(ACTION_NAMES)} | {
    name[0]: i for i, name in enumerate(ACTION_NAMES)
}


def parse_action(token: str, where: str) -> int:
    """One action: its index 0 … 4, its name (up, right, down, left, none) or first letter."""
    token = token.strip().lower()
    if token in _ACTION_WORDS:
        return _ACTION_WORDS[token]
    try:
        value = int(token)
    except ValueError:
        value = -1
    if not 0 <= value < N_ACTIONS:
        allowed = ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES))
        raise CliError(f"--actions: {where}: {token!r} is not an action; allowed: {allowed}")
    return value


def parse_actions(text: str, mode: str, n_robots: int) -> list[Any]:
    """Joint mode: ``"a,a,a,a;a,a,a,a;…"``, one vector of N actions per step. Round-robin mode:
    ``"a;a;a"`` or ``"a,a,a"``, one action per local step (robot t mod N)."""
    text = text.strip()
    if mode == "joint":
        steps = [s for s in text.split(";") if s.strip()]
        out = []
        for t, step in enumerate(steps):
            tokens = step.split(",")
            if len(tokens) != n_robots:
                raise CliError(
                    f"--actions: step {t + 1} has {len(tokens)} actions; expected {n_robots} "
                    "(one per robot, steps separated by ';')"
                )
            out.append([parse_action(a, f"step {t + 1}") for a in tokens])
        return out
    tokens = [a for a in text.replace(";", ",").split(",") if a.strip()]
    return [parse_action(a, f"step {t + 1}") for t, a in enumerate(tokens)]


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; must be ≥ 0")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text} is not allowed; must be a number > 0")
    return value


# --------------------------------------------------------------------------- render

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

actions: 0 up (y+1), 1 right (x+1), 2 down (y-1), 3 left (x-1), 4 none; names and first letters
(u r d l n) work too. An animation stops at the first terminal move (goal or a violation), which
its last frame shows highlighted.
"""


def add_render_command(subparsers: Any) -> None:
    """Register ``drrql render``."""
    from .task import task_fields

    p = subparsers.add_parser(
        "render",
        help="draw a configuration (.png) or animate an episode (.gif)",
        description=(
            "Draw one configuration of the hose task as a PNG (the start, --positions, or the\n"
            "state after the actions), or animate an episode as a GIF, one frame per move."
        ),
        epilog=_RENDER_EPILOG,
        formatter_class=_Formatter,
    )
    task = p.add_argument_group("task")
    task.add_argument(
        "--map", metavar="FILE", help="an ASCII map of the task (default: the paper's)"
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
        "--random",
        metavar="STEPS",
        type=_nonnegative_int,
        help="STEPS uniformly random moves (see --seed)",
    )
    play.add_argument("--seed", type=int, help="seed of --random (default 0)")
    play.add_argument(
        "--mode",
        choices=("joint", "round_robin"),
        default="joint",
        help="joint moves (all robots at once) or round-robin local moves (default: joint)",
    )
    out = p.add_argument_group("output")
    out.add_argument(
        "--out", metavar="PATH", required=True, help="the file to write: .png (a picture) or .gif"
    )
    out.add_argument(
        "--fps", type=_positive_float, default=4.0, help="GIF frames per second (default: 4)"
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
    if args.seed is not None and args.random is None:
        raise CliError("--seed: only with --random")

    from . import render

    task = build_task(args.map, args.set)
    start = None if args.positions is None else parse_positions(args.positions, task.n_robots)
    if args.actions is not None:
        actions = parse_actions(args.actions, args.mode, task.n_robots)
    elif args.random is not None:
        actions = render.random_actions(task, args.random, args.seed or 0, args.mode)
    else:
        actions = None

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


# --------------------------------------------------------------------------- train

_TRAIN_EPILOG = """\
examples:
  drrql train --episodes 10000 --seed 0 --out runs/drrql-msav-s0
  drrql train --learner drrql --preset authors-code --episodes 2000 --out runs/a
  drrql train --out runs/b alpha=0.2 lam=0.9 check_crossing=False
  drrql train --config my.toml --out runs/c       (flat keys or [task]/[learner] tables)

Fields (task and learner alike) are set as FIELD=VALUE after the options; see
drrql.config.LearnerConfig and drrql.HoseTask for every field and its default.
"""


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``field=value`` pairs of any run-config field (checked by the config)."""
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise CliError(f"{item!r} is not allowed; expected FIELD=VALUE")
        out[name] = parse_value(value.strip())
    return out


def run_config_from_args(args: argparse.Namespace):
    """The RunConfig of --config, --preset, --learner, --episodes and FIELD=VALUE overrides."""
    from .config import RunConfig, read_toml_overrides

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
    from .config import PRESETS

    p = subparsers.add_parser(
        "train",
        help="train one learner on one seed and write its run folder",
        description="Train one learner with the paper's protocol and write manifest.json,\n"
        "evaluations.csv, tip_cells.csv and tables.npz into --out (atomically).",
        epilog=_TRAIN_EPILOG,
        formatter_class=_Formatter,
    )
    p.add_argument(
        "--learner", help="drrql-msav (default), drrql, drrql-comm, centralized, or a baseline"
    )
    p.add_argument("--episodes", type=_positive_int, help="n_e, training episodes (default 10000)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="random seed (default 0)")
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

    from .protocol import train
    from .results import check_out_dir, write_run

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

    from .geds.transfer import train_on_geds
    from .results import write_run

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


def _positive_int(text: str) -> int:
    value = _nonnegative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; must be ≥ 1")
    return value


# --------------------------------------------------------------------------- experiment

_EXPERIMENT_EPILOG = """\
examples:
  drrql experiment quick                         (about a minute here)
  drrql experiment exp1 --out runs/exp1 --workers 2
  drrql experiment my_sweep.toml --backend ray --address auto
  drrql reproduce --out runs/reproduce           (exp1 + plot + report)

Shipped experiments: exp1, exp2, quick, ablations (see drrql/experiments/*.toml), and
transfer (the GEDS transfer study, the same as 'drrql transfer' with its defaults).
Rerunning a command skips finished runs and resumes unfinished ones from their checkpoints.
"""


def _add_sweep_options(p: Any) -> None:
    p.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="process pool (default) or Ray"
    )
    p.add_argument(
        "--address", help="Ray cluster address (ray backend; default: start a local instance)"
    )
    p.add_argument("--workers", type=_positive_int, help="parallel runs (default: one per core)")
    p.add_argument(
        "--checkpoint-every",
        type=_nonnegative_int,
        default=None,
        metavar="K",
        help="save each run's state every K episodes (0: never; default max(5000, n_e/20))",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per run)")


def add_experiment_command(subparsers: Any) -> None:
    """``drrql experiment``: every (learner, preset, n_e, seed) run of an experiment."""
    p = subparsers.add_parser(
        "experiment",
        help="run an experiment (shipped name or TOML file) on a local pool or Ray",
        description="Run every (case, preset, n_e, seed) of an experiment; each run writes its own\n"
        "folder atomically under OUT/runs/.",
        epilog=_EXPERIMENT_EPILOG,
        formatter_class=_Formatter,
    )
    p.add_argument(
        "experiment", metavar="NAME|FILE", help="exp1, exp2, quick, ablations or a TOML file"
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/NAME)")
    _add_sweep_options(p)
    p.set_defaults(func=cmd_experiment)


def _sweep(experiment_arg: str, out: str | None, args: argparse.Namespace):
    from pathlib import Path

    from .sweep import load_experiment, run_experiment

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
    )
    seconds = time.perf_counter() - t0
    print(f"{experiment.name}: {len(experiment.runs)} runs in {out_dir} ({seconds:.0f} s)")
    return out_dir


def cmd_experiment(args: argparse.Namespace) -> int:
    if args.experiment == "transfer":  # the GEDS transfer study is not a sweep of grid runs
        from .geds.experiment import markdown, run

        print(markdown(run(Path(args.out or "runs/transfer"), workers=args.workers or 2)))
        return 0
    _sweep(args.experiment, args.out, args)
    return 0


def add_reproduce_command(subparsers: Any) -> None:
    """``drrql reproduce``: the paper's Experiment 1, its figures and the report in one folder."""
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper's Experiment 1: run it, plot it, write report.md",
        description="drrql experiment EXPERIMENT + drrql plot + drrql report, into one folder.",
        epilog=_EXPERIMENT_EPILOG,
        formatter_class=_Formatter,
    )
    p.add_argument("--experiment", default="exp1", metavar="NAME|FILE", help="default exp1")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/NAME)")
    _add_sweep_options(p)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .plots import make_figures
    from .report import write_report

    out_dir = _sweep(args.experiment, args.out, args)
    for path in make_figures(out_dir):
        print(f"wrote {path}")
    print(f"wrote {write_report(out_dir)}")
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

    from .results import folder_kind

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
        formatter_class=_Formatter,
    )
    p.add_argument("dir", metavar="DIR", help="an experiment folder or a run folder")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from .plots import make_figures
    from .results import ResultsFolderError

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
    from .report import SEARCH_MODES

    p = subparsers.add_parser(
        "report",
        help="write report.md: figures, the paper's claims beside ours, environment",
        description="Write DIR/report.md from the result files alone (figures drawn when missing).",
        epilog=_REPORT_EPILOG,
        formatter_class=_Formatter,
    )
    p.add_argument("dir", metavar="DIR", help="an experiment folder or a run folder")
    p.add_argument(
        "--search",
        choices=SEARCH_MODES,
        default="auto",
        help="optimum by search: auto (default: round-robin always, joint only where a "
        "composed/joint greedy policy reached the goal), both, round-robin, none",
    )
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from .plots import figure_paths, make_figures
    from .report import write_report
    from .results import ResultsFolderError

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
    """``drrql transfer``: learning on the GEDS hose from scratch vs from grid tables (SPEC §4)."""
    p = subparsers.add_parser(
        "transfer",
        help="the transfer experiment: GEDS hose from scratch vs from grid-trained tables",
        description="For each seed: a grid run (authors-code preset), then the same GEDS budget\n"
        "from scratch and from that run's tables and vetoes; writes transfer.json and transfer.md.",
        formatter_class=_Formatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seeds", type=_positive_int, default=3, help="seeds 0 … K−1 (default 3)")
    p.add_argument(
        "--episodes", type=_positive_int, default=150, help="GEDS episodes per run (default 150)"
    )
    p.add_argument(
        "--grid-episodes", type=_positive_int, default=6000, help="grid episodes (default 6000)"
    )
    p.add_argument(
        "--eval-every", type=_positive_int, default=15, help="GEDS evaluation spacing (default 15)"
    )
    p.add_argument(
        "--workers", type=_positive_int, default=2, help="parallel GEDS runs (default 2)"
    )
    p.set_defaults(func=cmd_transfer)


def cmd_transfer(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .geds.experiment import markdown, run

    data = run(
        Path(args.out), args.seeds, args.episodes, args.grid_episodes, args.eval_every, args.workers
    )
    print(markdown(data))
    return 0


# --------------------------------------------------------------------------- main

#: The subcommand registrars, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable[[Any], None]] = [
    add_reproduce_command,
    add_experiment_command,
    add_train_command,
    add_transfer_command,
    add_render_command,
    add_plot_command,
    add_report_command,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``drrql`` parser with every subcommand registered."""
    parser = _Parser(
        prog=PROG,
        description="Distributed Round-Robin Q-Learning with Modular State-Action Vetoes for\n"
        "multirobot hose transportation (Fernandez-Gauna et al., PLoS ONE 2015).",
        epilog="Run 'drrql COMMAND --help' for a command's options and examples.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for register in SUBCOMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``drrql`` command line; returns the exit status (0 ok, 2 bad arguments)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_usage(sys.stderr)
        print(f"{PROG}: error: a command is required (see '{PROG} --help')", file=sys.stderr)
        return 2
    try:
        return int(func(args) or 0)
    except (CliError, ConfigError) as err:
        print(f"{PROG} {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{PROG} {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The transfer experiment (docs/spec.md §4.8): learning on GEDS from scratch vs from grid tables.

``python -m drrql.geds.experiment --out DIR [--seeds 3] [--episodes 150] [--grid-episodes 6000]
[--grid-learner drrql-msav] [--grid-preset authors-code] [--scratch-episodes 10000]``

For each seed: a grid run of the grid learner (:func:`drrql.protocol.train`, its preset as the
preset says, including ``check_crossing``) written to ``DIR/grid-seedS``; then, on GEDS with the
same learner and preset (:func:`drrql.geds.transfer.train_on_geds`, the compiled loop):

* ``transfer`` — ``--episodes`` GEDS episodes from that grid run's tables and vetoes (the
  transfer budget), a greedy evaluation every ``--eval-every``;
* ``scratch`` — ``--scratch-episodes`` GEDS episodes from empty tables, a greedy evaluation every
  ``--scratch-eval-every``. Its evaluations carry the training seconds spent so far, so it is
  also read *at equal wall time*: its greedy outcome at the last evaluation reached within the
  transfer condition's whole wall time (the grid run plus the GEDS transfer run).

Recorded per run: the greedy outcome, length and return at each evaluation, the first GEDS
episode whose greedy policy reaches the goal (``first_greedy_goal_episode``), relearned vetoes,
simulated and wall time, training moves per second. Results: ``DIR/transfer.json`` and
``DIR/transfer.md``. The GEDS runs go to ``--workers`` processes.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ..atomic import atomic_write
from ..config import RunConfig


def _geds_run(args: tuple[dict, int, int, int, str | None, str]) -> dict[str, Any]:
    from .transfer import train_on_geds

    cfg_dict, seed, episodes, every, init, condition = args
    r = train_on_geds(RunConfig.from_dict(cfg_dict), seed, episodes, init, eval_every=every)
    return {"condition": condition, **r.summary()}


def at_wall_time(run: dict[str, Any], seconds: float) -> dict[str, Any] | None:
    """The last evaluation of ``run`` whose training time is within ``seconds`` (or None)."""
    got = [e for e in run["evaluations"] if e["train_seconds"] <= seconds]
    return got[-1] if got else None


def run(out: Path, seeds: int = 3, episodes: int = 150, grid_episodes: int = 6000,
        eval_every: int = 15, workers: int = 2, *, grid_learner: str = "drrql-msav",
        grid_preset: str = "authors-code", scratch_episodes: int = 10_000,
        scratch_eval_every: int = 100) -> dict[str, Any]:  # fmt: skip
    from ..protocol import train
    from ..results import write_run

    out.mkdir(parents=True, exist_ok=True)
    cfg = RunConfig.from_overrides(
        {"episodes": grid_episodes, "learner": grid_learner}, preset=grid_preset
    )
    grid: list[dict[str, Any]] = []
    jobs: list[tuple[dict, int, int, int, str | None, str]] = []
    for seed in range(seeds):
        t0 = time.perf_counter()
        r = train(cfg, seed, progress=False)
        wall = time.perf_counter() - t0
        folder = write_run(out / f"grid-seed{seed}", r, wall, overwrite=True)
        first = r.first_goal("round_robin")
        grid.append(
            {"seed": seed, "episodes": grid_episodes, "wall_seconds": wall,
             "train_seconds": r.train_seconds, "local_moves": r.local_moves,
             "first_greedy_goal_episode": first.episode if first else None,
             "final_greedy": vars(r.evaluations[-1]) if r.evaluations else None}
        )  # fmt: skip
        jobs.append((cfg.to_dict(), seed, episodes, eval_every, str(folder), "transfer"))
        jobs.append((cfg.to_dict(), seed, scratch_episodes, scratch_eval_every, None, "scratch"))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        runs = list(pool.map(_geds_run, jobs))
    transfer = [r for r in runs if r["condition"] == "transfer"]
    scratch = [r for r in runs if r["condition"] == "scratch"]
    for t, s, g in zip(transfer, scratch, grid, strict=True):
        budget = g["wall_seconds"] + t["wall_seconds"]
        s["equal_wall_seconds"] = budget
        s["at_equal_wall_time"] = at_wall_time(s, budget)
    data = {
        "grid_learner": grid_learner,
        "preset": grid_preset,
        "grid_episodes": grid_episodes,
        "geds_episodes": episodes,
        "scratch_episodes": scratch_episodes,
        "eval_every": eval_every,
        "scratch_eval_every": scratch_eval_every,
        "seeds": seeds,
        "machine_cores": os.cpu_count(),
        "workers": workers,
        "experiment_wall_seconds": time.perf_counter() - t0,
        "first_greedy_goal": {
            "transfer": [r["first_greedy_goal_episode"] for r in transfer],
            "scratch": [r["first_greedy_goal_episode"] for r in scratch],
            "grid": [g["first_greedy_goal_episode"] for g in grid],
        },
        "grid": grid,
        "scratch": scratch,
        "transfer": transfer,
    }
    for name, text in (
        ("transfer.json", json.dumps(data, indent=2) + "\n"),
        ("transfer.md", markdown(data)),
    ):
        atomic_write(out / name, text)  # a file that exists is complete
    return data


def _first_goal_seconds(r: dict[str, Any]) -> str:
    for e in r["evaluations"]:
        if e["outcome"] == "goal":
            return f"{e['train_seconds']:.1f}"
    return "–"


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# Transfer: GEDS from scratch vs from grid tables",
        "",
        f"Grid learner {data['grid_learner']} (preset {data['preset']}), grid runs of "
        f"{data['grid_episodes']} episodes; transfer: {data['geds_episodes']} GEDS episodes from "
        f"the grid tables, greedy evaluation every {data['eval_every']}; from scratch: "
        f"{data['scratch_episodes']} GEDS episodes, evaluation every "
        f"{data['scratch_eval_every']}; {data['seeds']} seeds; {data['machine_cores']} cores, "
        f"{data['workers']} GEDS runs at a time.",
        "",
        "| condition | seed | first greedy goal (GEDS ep.) | its training s | final greedy "
        "outcome / length | relearned vetoes | vetoes at start | moves | moves/s | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cond in ("transfer", "scratch"):
        for r in data[cond]:
            last = r["evaluations"][-1]
            lines.append(
                f"| {cond} | {r['seed']} | {r['first_greedy_goal_episode']} | "
                f"{_first_goal_seconds(r)} | {last['outcome']} / {last['length']} | "
                f"{r['relearned_vetoes']} | {r['vetoes_at_start']} | {r['local_moves']} | "
                f"{r['moves_per_second']:.0f} | {r['wall_seconds']:.1f} |"
            )
    lines += [
        "",
        "From scratch at equal wall time (the transfer condition's grid run + GEDS run):",
        "",
        "| seed | wall budget s | last evaluation within it: episode, greedy outcome / length |",
        "|---|---|---|",
    ]
    for r in data["scratch"]:
        e = r.get("at_equal_wall_time")
        got = f"{e['episode']}, {e['outcome']} / {e['length']}" if e else "none"
        lines.append(f"| {r['seed']} | {r['equal_wall_seconds']:.1f} | {got} |")
    lines += [
        "",
        "Greedy outcome/length at each transfer evaluation (episode: outcome/length):",
        "",
    ]
    for r in data["transfer"]:
        ev = ", ".join(f"{e['episode']}: {e['outcome']}/{e['length']}" for e in r["evaluations"])
        lines.append(f"- transfer seed {r['seed']}: {ev}")
    lines += ["", "Grid runs:", ""]
    for g in data["grid"]:
        lines.append(
            f"- seed {g['seed']}: first greedy goal at grid episode "
            f"{g['first_greedy_goal_episode']}, {g['train_seconds']:.1f} s training, "
            f"{g['wall_seconds']:.1f} s wall"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from .transfer import GEDS_LEARNERS

    ap = argparse.ArgumentParser(prog="python -m drrql.geds.experiment", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=150, help="GEDS episodes per transfer run")
    ap.add_argument("--grid-episodes", type=int, default=6000)
    ap.add_argument("--eval-every", type=int, default=15)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grid-learner", choices=GEDS_LEARNERS, default="drrql-msav")
    ap.add_argument("--grid-preset", default="authors-code")
    ap.add_argument("--scratch-episodes", type=int, default=10_000)
    ap.add_argument("--scratch-eval-every", type=int, default=100)
    a = ap.parse_args(argv)
    data = run(a.out, a.seeds, a.episodes, a.grid_episodes, a.eval_every, a.workers,
               grid_learner=a.grid_learner, grid_preset=a.grid_preset,
               scratch_episodes=a.scratch_episodes, scratch_eval_every=a.scratch_eval_every)  # fmt: skip
    print(markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The transfer experiment (docs/spec.md §4.8): learning on GEDS from scratch vs from grid tables.

``python -m drrql.geds.experiment --out DIR [--seeds 3] [--episodes 150] [--grid-episodes 6000]``

For each seed: a grid run (:func:`drrql.protocol.train`, preset ``authors-code`` as the preset
says, including ``check_crossing=false``) written to ``DIR/grid-seedS``; then the same GEDS
budget of episodes twice — from scratch and from that grid run's tables and vetoes
(:func:`drrql.geds.transfer.train_on_geds`). Recorded per run: the greedy round-robin policy's
outcome, length and return at each evaluation, episodes until it first reaches the goal,
relearned vetoes, simulated and wall time. Results: ``DIR/transfer.json`` and ``DIR/transfer.md``.

Budget: a GEDS move costs about 2–3 ms here (Newton solve plus read-outs, Python-driven), and a
greedy or late-training episode runs tens to hundreds of moves, so 150 episodes with an
evaluation every 15 take about a minute per (seed, condition) on this 2-core machine; the two
conditions of a seed run in parallel.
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


def _geds_run(args: tuple[dict, int, int, int, str | None]) -> dict[str, Any]:
    from .transfer import train_on_geds

    cfg_dict, seed, episodes, every, init = args
    r = train_on_geds(RunConfig.from_dict(cfg_dict), seed, episodes, init, eval_every=every)
    return r.summary()


def run(out: Path, seeds: int = 3, episodes: int = 150, grid_episodes: int = 6000,
        eval_every: int = 15, workers: int = 2) -> dict[str, Any]:  # fmt: skip
    from ..protocol import train
    from ..results import write_run

    out.mkdir(parents=True, exist_ok=True)
    cfg = RunConfig.from_overrides({"episodes": grid_episodes}, preset="authors-code")
    grid: list[dict[str, Any]] = []
    jobs = []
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
        for init in (None, str(folder)):
            jobs.append((cfg.to_dict(), seed, episodes, eval_every, init))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        runs = list(pool.map(_geds_run, jobs))
    data = {
        "preset": "authors-code",
        "grid_episodes": grid_episodes,
        "geds_episodes": episodes,
        "eval_every": eval_every,
        "seeds": seeds,
        "machine_cores": os.cpu_count(),
        "experiment_wall_seconds": time.perf_counter() - t0,
        "grid": grid,
        "scratch": [r for r in runs if r["init_from"] is None],
        "transfer": [r for r in runs if r["init_from"] is not None],
    }
    for name, text in (
        ("transfer.json", json.dumps(data, indent=2) + "\n"),
        ("transfer.md", markdown(data)),
    ):
        atomic_write(out / name, text)  # a file that exists is complete
    return data


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# Transfer: GEDS from scratch vs from grid tables",
        "",
        f"Preset authors-code; grid runs of {data['grid_episodes']} episodes; "
        f"{data['geds_episodes']} GEDS episodes per run, greedy evaluation every "
        f"{data['eval_every']}; {data['seeds']} seeds; {data['machine_cores']} cores.",
        "",
        "| condition | seed | first greedy goal (GEDS ep.) | final greedy outcome / length "
        "| relearned vetoes | vetoes at start | moves | simulated s | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cond in ("scratch", "transfer"):
        for r in data[cond]:
            last = r["evaluations"][-1]
            lines.append(
                f"| {cond} | {r['seed']} | {r['first_greedy_goal_episode']} | "
                f"{last['outcome']} / {last['length']} | {r['relearned_vetoes']} | "
                f"{r['vetoes_at_start']} | {r['local_moves']} | {r['simulated_seconds']:.0f} | "
                f"{r['wall_seconds']:.1f} |"
            )
    lines += ["", "Greedy outcome/length at each evaluation (episode: outcome/length):", ""]
    for cond in ("scratch", "transfer"):
        for r in data[cond]:
            ev = ", ".join(
                f"{e['episode']}: {e['outcome']}/{e['length']}" for e in r["evaluations"]
            )
            lines.append(f"- {cond} seed {r['seed']}: {ev}")
    lines += ["", "Grid runs:", ""]
    for g in data["grid"]:
        lines.append(
            f"- seed {g['seed']}: first greedy goal at grid episode "
            f"{g['first_greedy_goal_episode']}, {g['train_seconds']:.1f} s training"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drrql.geds.experiment", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=150, help="GEDS episodes per run")
    ap.add_argument("--grid-episodes", type=int, default=6000)
    ap.add_argument("--eval-every", type=int, default=15)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    data = run(a.out, a.seeds, a.episodes, a.grid_episodes, a.eval_every, a.workers)
    print(markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

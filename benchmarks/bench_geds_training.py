"""GEDS training throughput: the compiled loop (drrql.geds.loop) against the Python-driven one.

For each preset (``authors-code``, ``paper``) and learner (``drrql-msav``, ``drrql``): local moves
per second of training on the GEDS hose from scratch (``--episodes`` episodes, ``--seeds`` seeds,
median reported; numba compilation timed apart, before), the same loop with the grid's rules
inside the step (``physics = GRID_RULES``: what the loop costs without the hose), and the Newton
iterations and solves behind it. With ``--baseline-src DIR`` (``src/`` of an older commit, e.g.
``git archive 2b2b725 src | tar -x -C DIR``) the older Python-driven ``train_on_geds`` is timed
on the same machine in a subprocess, from scratch, for ``--baseline-episodes`` episodes.

``python benchmarks/bench_geds_training.py --out docs/benchmarks/geds_training.json``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from drrql.config import RunConfig
from drrql.geds import step
from drrql.geds.env import GedsHoseWorld
from drrql.geds.transfer import train_geds_episodes, train_on_geds
from drrql.learners.round_robin import RoundRobinLearner

BASELINE = r"""
import json, sys, time
import drrql
from drrql.config import RunConfig
from drrql.geds.transfer import train_on_geds
preset, learner, episodes, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
cfg = RunConfig.from_overrides({"episodes": episodes, "learner": learner}, preset=preset)
train_on_geds(cfg, 99, episodes=2, eval_every=2)  # compile
r = train_on_geds(cfg, seed, episodes=episodes, eval_every=episodes)
print(json.dumps({"moves": r.local_moves, "train_seconds": r.train_seconds,
                  "source": drrql.__file__}))
"""


def compiled(preset: str, learner: str, episodes: int, seed: int) -> dict:
    cfg = RunConfig.from_overrides({"episodes": episodes, "learner": learner}, preset=preset)
    r = train_on_geds(cfg, seed, eval_every=episodes)
    c = r.world
    return {"moves": r.local_moves, "train_seconds": r.train_seconds,
            "moves_per_s": r.local_moves / r.train_seconds, "world": c}  # fmt: skip


def loop_only(preset: str, learner: str, episodes: int, seed: int) -> dict:
    """The compiled GEDS loop with the grid's rules in the step: the loop's own cost."""
    cfg = RunConfig.from_overrides({"episodes": episodes, "learner": learner}, preset=preset)
    lr = RoundRobinLearner(cfg.task, cfg.learner)
    world = GedsHoseWorld(cfg.task).with_physics(step.GRID_RULES)
    t0 = time.perf_counter()
    train_geds_episodes(lr, world, 0, episodes, np.random.default_rng(seed))
    wall = time.perf_counter() - t0
    return {"moves": lr.local_moves, "train_seconds": wall, "moves_per_s": lr.local_moves / wall}


def solve_profile(preset: str, episodes: int, seed: int) -> dict:
    """Solves, Newton iterations and unconverged solves per move in a from-scratch run."""
    cfg = RunConfig.from_overrides({"episodes": episodes}, preset=preset)
    lr = RoundRobinLearner(cfg.task, cfg.learner)
    world = GedsHoseWorld(cfg.task)
    t0 = time.perf_counter()
    train_geds_episodes(lr, world, 0, episodes, np.random.default_rng(seed))
    wall = time.perf_counter() - t0
    c = world.arrays.counters
    return {
        "moves": int(c[step.MOVES]),
        "solves": int(c[step.SOLVES]),
        "newton_iterations_per_solve": float(c[step.NEWTON_ITERATIONS] / max(1, c[step.SOLVES])),
        "unconverged_solves": int(c[step.UNCONVERGED]),
        "microseconds_per_solve": 1e6 * wall / max(1, int(c[step.SOLVES])),
    }


def baseline(src: Path, preset: str, learner: str, episodes: int, seed: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    run = subprocess.run(
        [sys.executable, "-c", BASELINE, preset, learner, str(episodes), str(seed)],
        env=env, check=True, capture_output=True, text=True,
    )  # fmt: skip
    got = json.loads(run.stdout.splitlines()[-1])
    assert str(src) in got["source"], got["source"]
    return {**got, "moves_per_s": got["moves"] / got["train_seconds"]}


def _median(rows: list[dict]) -> dict:
    return {
        "moves_per_s_median": statistics.median(r["moves_per_s"] for r in rows),
        "moves_per_s_runs": [r["moves_per_s"] for r in rows],
        "moves_runs": [r["moves"] for r in rows],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/benchmarks/geds_training.json"))
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--baseline-src", type=Path)
    ap.add_argument("--baseline-episodes", type=int, default=300)
    a = ap.parse_args()
    t0 = time.perf_counter()
    compiled("authors-code", "drrql-msav", 2, 0)  # compile (or load numba's cache)
    loop_only("authors-code", "drrql-msav", 2, 0)
    out: dict = {
        "benchmark": "geds_training_local_moves_per_second",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "compile_or_cache_load_s": time.perf_counter() - t0,
        "episodes": a.episodes,
        "seeds": a.seeds,
        "world": GedsHoseWorld(RunConfig.from_overrides({}).task).describe(),
        "results": {},
    }
    for preset in ("authors-code", "paper"):
        for learner in ("drrql-msav", "drrql"):
            key = f"{preset}/{learner}"
            row = {
                "compiled": _median([compiled(preset, learner, a.episodes, s) for s in range(a.seeds)]),
                "compiled_loop_with_grid_rules": _median(
                    [loop_only(preset, learner, a.episodes, s) for s in range(a.seeds)]
                ),
            }  # fmt: skip
            if a.baseline_src and learner == "drrql-msav":
                row["python_driven_baseline"] = _median(
                    [baseline(a.baseline_src, preset, learner, a.baseline_episodes, s)
                     for s in range(a.seeds)]
                )  # fmt: skip
                row["python_driven_baseline"]["episodes"] = a.baseline_episodes
                same = _median([compiled(preset, learner, a.baseline_episodes, s)
                                for s in range(a.seeds)])  # fmt: skip
                row["compiled_at_baseline_episodes"] = same
                row["speedup_at_baseline_episodes"] = (
                    same["moves_per_s_median"] / row["python_driven_baseline"]["moves_per_s_median"]
                )
            out["results"][key] = row
            print(key, json.dumps(row), flush=True)
        out["results"][f"{preset}/solves"] = solve_profile(preset, a.episodes, 0)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

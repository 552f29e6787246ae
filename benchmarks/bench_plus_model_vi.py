"""How good is the best policy under drrql-plus's own learned model? (a diagnostic, not a test)

Trains drrql-plus under slip for ``--episodes`` episodes on each seed, measures the greedy
round-robin success rate over ``--rollouts`` rollouts (the evaluation cap), then value-iterates
every robot's learned model to convergence (``--sweeps`` full Gauss–Seidel sweeps of the same
backups the learner uses, :func:`drrql.learners.plus.values.backup`) at each planning discount
in ``--gammas`` and measures the greedy success again. If the success stays where training left
it, the online sweeps have already converged and the discount is not what limits it: what the
model knows is.

Run: ``python benchmarks/bench_plus_model_vi.py --out docs/benchmarks/plus_model_vi.json``
(two seeds in parallel on 2 cores: about 10 minutes).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time
from typing import Any

import numpy as np
from numba import njit

from drrql.config import RunConfig
from drrql.constants import GOAL, N_ACTIONS
from drrql.learners.plus.values import backup, slip_estimate
from drrql.protocol import train


@njit(cache=True)
def sweep_models(a, p, lay, sweeps):
    """``sweeps`` backups of every entry of every robot's model, newest rows first."""
    for i in range(a.size.shape[0]):
        p_slip = slip_estimate(a, i)
        for _ in range(sweeps):
            for row in range(a.size[i] - 1, -1, -1):
                for b in range(N_ACTIONS):
                    backup(a, i, row, b, p, p_slip, lay)


def success(learner: Any, rollouts: int, cap: int, seed: int = 12345) -> float:
    rng = np.random.default_rng(seed)
    goals = sum(learner.evaluate("round_robin", cap, rng)[1] == GOAL for _ in range(rollouts))
    return goals / rollouts


def one_seed(args: tuple[int, argparse.Namespace]) -> dict[str, Any]:
    seed, opt = args
    config = RunConfig.from_overrides(
        {
            "learner": "drrql-plus", "episodes": opt.episodes, "slip": opt.slip,
            "eval_every": opt.episodes, "eval_start": opt.episodes, "eval_episodes": 1,
        }
    )  # fmt: skip
    t0 = time.perf_counter()
    learner = train(config, seed, progress=False).learner
    cap = config.learner.eval_cycles
    out: dict[str, Any] = {
        "seed": seed,
        "train_wall_seconds": round(time.perf_counter() - t0, 1),
        "rows_per_robot": int(learner.table.size[0]),
        "success_as_trained": success(learner, opt.rollouts, cap),
        "value_iteration": [],
    }
    trained = learner.params
    for gamma in opt.gammas:
        learner.params = trained._replace(plan_gamma=gamma)
        t0 = time.perf_counter()
        sweep_models(learner.arrays(), learner.params, learner.task.layout, opt.sweeps)
        out["value_iteration"].append(
            {
                "plan_gamma": gamma,
                "success": success(learner, opt.rollouts, cap),
                "sweep_seconds": round(time.perf_counter() - t0, 1),
            }
        )
    print(json.dumps(out), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--slip", type=float, default=0.1)
    ap.add_argument("--gammas", type=float, nargs="+", default=[0.99, 0.999])
    ap.add_argument("--sweeps", type=int, default=40)
    ap.add_argument("--rollouts", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", help="write the JSON here (default: print it)")
    opt = ap.parse_args()
    with mp.get_context("spawn").Pool(opt.workers) as pool:
        runs = pool.map(one_seed, [(seed, opt) for seed in opt.seeds])
    report = {
        "benchmark": "bench_plus_model_vi",
        "task": f"paper, slip {opt.slip}, {opt.episodes} training episodes",
        "machine": platform.machine(),
        "python": platform.python_version(),
        "sweeps": opt.sweeps,
        "rollouts": opt.rollouts,
        "runs": runs,
    }
    text = json.dumps(report, indent=1) + "\n"
    if opt.out:
        from drrql.atomic import atomic_write

        atomic_write(opt.out, text)
    else:
        print(text)


if __name__ == "__main__":
    main()

"""What the joint planner's trials buy: drrql-plus's composed success under slip, and its cost.

Trains ``drrql-plus`` under slip for each seed (the protocol's ``train``, one evaluation point
at the end), then plays the composed policy on the final tables ``--rollouts`` times for each
``joint_trials`` in ``--trials`` (0: the composition alone, docs/spec.md §6.4), each from a
fresh planner on the same evaluation stream (rng 12345). Per case it reports the success rate,
the success of each quarter of the rollouts (a point's first rollouts are the least planned)
and the seconds the rollouts took.

Prints one JSON object. Run:
``python benchmarks/bench_joint_plan.py [--seeds 0 1 2] [--slip 0.1] [--trials 0 30 100 300]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from drrql.config import RunConfig
from drrql.constants import GOAL
from drrql.protocol import train


def one_seed(seed: int, slip: float, episodes: int, rollouts: int, trials: list[int]) -> dict:
    cfg = RunConfig.from_overrides(
        {"learner": "drrql-plus", "episodes": episodes, "slip": slip}
        | {"eval_every": episodes, "eval_start": episodes, "eval_episodes": 1}
    )
    t0 = time.perf_counter()
    learner = train(cfg, seed, progress=False).learner
    out: dict = {"seed": seed, "slip": slip, "episodes": episodes}
    out["train_seconds"] = time.perf_counter() - t0
    for count in trials:
        learner.params = learner.params._replace(joint_trials=count)
        learner.models_changed()  # a fresh planner
        rng = np.random.default_rng(12345)
        t0 = time.perf_counter()
        goals = [
            learner.evaluate("composed", cfg.learner.eval_cycles, rng)[1] == GOAL
            for _ in range(rollouts)
        ]
        quarter = max(1, rollouts // 4)
        out[f"trials_{count}"] = {
            "success": sum(goals) / rollouts,
            "quarters": [
                sum(goals[k : k + quarter]) / quarter for k in range(0, rollouts, quarter)
            ],
            "seconds": time.perf_counter() - t0,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--slip", type=float, default=0.1)
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--rollouts", type=int, default=400)
    parser.add_argument("--trials", type=int, nargs="+", default=[0, 30, 100, 300])
    args = parser.parse_args()
    cases = [
        one_seed(seed, args.slip, args.episodes, args.rollouts, args.trials) for seed in args.seeds
    ]
    print(json.dumps({"benchmark": "bench_joint_plan", "cases": cases}, indent=1))


if __name__ == "__main__":
    main()

"""Training seconds per episode of every shipped learner on the paper's task: the numbers the
registry's ``episode_seconds`` holds, from which sweeps estimate their time.

Each learner trains ``--episodes`` episodes (its defaults under the ``paper`` preset, the
schedule of that n_e) from a fresh learner after a warm-up call (numba compile or cache load,
not timed); the JSON gives the median over ``--repeats`` runs of seconds per episode, beside the
registry's value.

Run: ``python benchmarks/bench_episode_cost.py [--episodes 5000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

from drrql.config import RunConfig
from drrql.learners import registry
from drrql.protocol import make_learner, warm_up


def seconds_per_episode(name: str, episodes: int) -> float:
    config = RunConfig.from_overrides({"learner": name, "episodes": episodes}, preset="paper")
    learner = make_learner(config)
    start = time.perf_counter()
    learner.train(0, episodes, np.random.default_rng(0))
    return (time.perf_counter() - start) / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    out: dict[str, dict[str, float]] = {}
    for name in registry.learner_names():
        warm_up(RunConfig.from_overrides({"learner": name, "episodes": 10}, preset="paper"))
        runs = [seconds_per_episode(name, args.episodes) for _ in range(args.repeats)]
        out[name] = {
            "seconds_per_episode": statistics.median(runs),
            "registry": registry.get(name).episode_seconds,
        }
    print(
        json.dumps(
            {
                "episodes": args.episodes,
                "repeats": args.repeats,
                "machine": platform.processor() or platform.machine(),
                "learners": out,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()

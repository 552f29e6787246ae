"""Cost of drrql-plus beside D-RR-QL+MSAV under ``authors-code``, in one run, on the paper's task.

For each learner and seed: train with a greedy evaluation every ``--every`` episodes until the
first evaluation that reaches the goal (or ``--max-episodes``), and report the training seconds
to that point (compile excluded: every kernel is warmed first; evaluations excluded), the local
(real) moves trained, the cost per real move (backups included for drrql-plus), and the memory
per visited state — the saved payload (``table_bytes``: the arrays of the visited rows) and the
allocated bytes (spare capacity and indexes included), each divided by the visited states.
drrql-plus is also run with ``plan = "none"`` so that the planning's share of the cost shows.

Prints one JSON object (medians over the seeds beside each seed's numbers). Run:
``python benchmarks/bench_plus.py [--seeds 0 1 2] [--every 50] [--max-episodes 20000]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import statistics
import time
from typing import Any

import numba

from drrql.config import RunConfig
from drrql.errors import TrainingStoppedError
from drrql.protocol import train, warm_up
from drrql.results import state_bytes

CASES = (
    ("drrql-plus", "paper", {}),
    ("drrql-plus", "paper", {"plan": "none"}),
    ("drrql-msav", "authors-code", {}),
)


def time_to_first_goal(config: RunConfig, seed: int) -> dict[str, Any]:
    """Train until the first greedy goal; the numbers of that moment."""
    state: dict[str, Any] = {"reached": None}

    def on_evaluation(result: Any) -> None:
        goals = [e.episode for e in result.evaluations if e.outcome == "goal"]
        if goals and state["reached"] is None:
            state["reached"] = min(goals)
            state["train_seconds"] = result.train_seconds
            state["learner"] = result.learner

    result = None
    with contextlib.suppress(TrainingStoppedError):  # stopped at the first greedy goal
        result = train(
            config,
            seed,
            progress=False,
            on_evaluation=on_evaluation,
            should_stop=lambda: state["reached"] is not None,
            on_event=lambda _: None,
        )
    learner = state.get("learner") or (result.learner if result else None)
    assert learner is not None
    seconds = state.get("train_seconds", result.train_seconds if result else float("nan"))
    moves = learner.local_moves
    visited = learner.visited_states()
    return {
        "seed": seed,
        "first_greedy_goal": state["reached"],
        "train_seconds": seconds,
        "local_moves": moves,
        "us_per_real_move": 1e6 * seconds / max(moves, 1),
        "visited_states": visited,
        "payload_bytes_per_state": state_bytes(learner.state_arrays()) / max(visited, 1),
        "allocated_bytes_per_state": learner.nbytes() / max(visited, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--every", type=int, default=50, help="episodes between evaluations")
    parser.add_argument("--max-episodes", type=int, default=20_000)
    args = parser.parse_args()
    out: dict[str, Any] = {
        "benchmark": "bench_plus",
        "task": "paper (19x19, 4 robots, L = 4), deterministic",
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "numba": numba.__version__,
        "cases": [],
    }
    for learner, preset, overrides in CASES:
        config = RunConfig.from_overrides(
            {
                "learner": learner,
                "episodes": args.max_episodes,
                "eval_start": args.every,
                "eval_every": args.every,
                **overrides,
            },
            preset=preset,
        )
        compile_seconds = warm_up(config)
        runs = [time_to_first_goal(config, seed) for seed in args.seeds]
        out["cases"].append(
            {
                "learner": learner,
                "preset": preset,
                "overrides": overrides,
                "compile_or_cache_seconds": compile_seconds,
                "median": {
                    key: statistics.median(r[key] for r in runs)
                    for key in (
                        "train_seconds",
                        "local_moves",
                        "us_per_real_move",
                        "payload_bytes_per_state",
                        "allocated_bytes_per_state",
                    )
                },
                "runs": runs,
            }
        )
    out["written_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

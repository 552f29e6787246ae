"""Throughput of the compiled rules kernel: random round-robin and joint play on the paper's task.

Prints one JSON object: local moves per second (a joint step counts N), median of several runs,
with the numba compile time (first call) reported apart. Run: ``python benchmarks/bench_rules.py``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np
from numba import njit

from drrql import HoseTask
from drrql.constants import N_ACTIONS, OK
from drrql.rules import copy_vertices, joint_move_into, local_move_into, obstacle_flags


@njit(cache=True)
def random_round_robin(lay, start, n_moves, rng, with_flags):
    """Uniform random local moves, robot t mod N at local step t, reset on every terminal move."""
    n = start.shape[0] - 1
    pos = start.copy()
    new = np.empty_like(pos)
    scratch = np.empty_like(pos)
    episodes = 0
    checksum = 0
    for t in range(n_moves):
        robot = t % n
        if with_flags:
            checksum += obstacle_flags(pos, robot, lay, scratch)
        outcome, bits = local_move_into(pos, robot, rng.integers(0, N_ACTIONS), lay, new)
        checksum += bits
        if outcome == OK:
            copy_vertices(new, pos)
        else:
            copy_vertices(start, pos)
            episodes += 1
    return episodes, checksum


@njit(cache=True)
def random_joint(lay, start, n_steps, rng):
    """Uniform random joint moves, reset on every terminal move."""
    n = start.shape[0] - 1
    pos = start.copy()
    new = np.empty_like(pos)
    actions = np.empty(n, dtype=np.int64)
    episodes = 0
    for _ in range(n_steps):
        for r in range(n):
            actions[r] = rng.integers(0, N_ACTIONS)
        outcome, _ = joint_move_into(pos, actions, lay, new)
        if outcome == OK:
            copy_vertices(new, pos)
        else:
            copy_vertices(start, pos)
            episodes += 1
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=2_000_000, help="local moves per run")
    parser.add_argument("--repeats", type=int, default=5, help="runs per case (median reported)")
    args = parser.parse_args()
    task = HoseTask()
    lay, start = task.layout, task.start_vertices
    n = task.n_robots

    t0 = time.perf_counter()
    random_round_robin(lay, start, 10, np.random.default_rng(0), True)
    random_joint(lay, start, 10, np.random.default_rng(0))
    compile_seconds = time.perf_counter() - t0

    def rate(fn, moves_per_call) -> dict:
        times = []
        for rep in range(args.repeats):
            t = time.perf_counter()
            fn(np.random.default_rng(rep))
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        return {
            "median_seconds": med,
            "local_moves_per_second": moves_per_call / med,
            "runs": times,
        }

    m = args.moves
    result = {
        "benchmark": "rules_kernel_random_play",
        "task": "paper (N=4, 19x19, L=4, crossing checked)",
        "compile_seconds_first_call": compile_seconds,
        "moves_per_run": m,
        "repeats": args.repeats,
        "round_robin": rate(lambda g: random_round_robin(lay, start, m, g, False), m),
        "round_robin_with_flags": rate(lambda g: random_round_robin(lay, start, m, g, True), m),
        "joint": rate(lambda g: random_joint(lay, start, m // n, g), (m // n) * n),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Wall time of the optimum search (A*, :mod:`drrql.search`) on the paper's task.

Prints one JSON object: for the round-robin and the joint search, with and without the crossing
check, the length found, the nodes expanded and the median wall time of several runs. Reported
apart: the first call's time in this process (numba cache load, or compilation without a cache)
and the compilation time proper, measured in a subprocess with an empty numba cache. Run:
``python benchmarks/bench_search.py [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numba

from drrql import HoseTask
from drrql.search import fewest_joint_steps, fewest_round_robin_moves

TINY = dict(half_width=5, start=((1, 0), (3, 0)), goal=(4, 0), max_segment=2.0)

_FIRST_CALLS = f"""
import time
from drrql import HoseTask
from drrql.search import fewest_joint_steps, fewest_round_robin_moves
tiny = HoseTask(**{TINY!r})
t0 = time.perf_counter()
fewest_round_robin_moves(tiny)
fewest_joint_steps(tiny)
print(time.perf_counter() - t0)
"""


def cold_compile_seconds() -> float:
    """Seconds of the first round-robin and joint search in a fresh process, empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run(
            [sys.executable, "-c", _FIRST_CALLS],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per case (median reported)")
    args = parser.parse_args()

    tiny = HoseTask(**TINY)
    t0 = time.perf_counter()
    fewest_round_robin_moves(tiny)
    fewest_joint_steps(tiny)
    first_call_seconds = time.perf_counter() - t0

    cases = {}
    for crossing in (True, False):
        task = HoseTask(check_crossing=crossing)
        for kind, search in (
            ("round_robin", fewest_round_robin_moves),
            ("joint", fewest_joint_steps),
        ):
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                res = search(task)
                times.append(time.perf_counter() - t)
            cases[f"{kind}{'' if crossing else '_no_crossing'}"] = {
                "length": res.length,
                "cycles": res.cycles,
                "states_expanded": res.states_expanded,
                "median_seconds": statistics.median(times),
                "runs": times,
            }

    result = {
        "benchmark": "optimum_search_astar",
        "task": "paper (N=4, 19x19, L=4, start R1 (1,2) R2 (3,1) R3 (2,3) R4 (2,5), goal (-2,-2))",
        "first_call_seconds": first_call_seconds,
        "compile_seconds_empty_cache": cold_compile_seconds(),
        "repeats": args.repeats,
        "cases": cases,
        "numba_threads": numba.get_num_threads(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Simulated steps per second of the GEDS hose (implicit Euler, dt = 1 ms) on one core.

Scenario per run: the default hose (ℓ = 8 m, 4 robots at u = ¼, ½, ¾, 1, α = 1/s, no gravity);
every 200 steps (0.2 s) the robots' targets jump by one cell (0.5 m) in a random direction, so the
bounded robot forces saturate and the Newton solve works; ``n_steps`` steps per run. Prints one
JSON object: for 8, 16 and 32 control points the median steps/s over ``--runs`` runs, the mean
Newton iterations per step, and the quasi-static solve time per one-cell move; the numba compile
time (first call) is reported apart. Run: ``python benchmarks/bench_geds.py``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

from drrql.constants import ACTION_DELTAS
from drrql.geds import GedsHose, HoseParams

CELL = 0.5  # m


def one_run(n_ctrl: int, n_steps: int, seed: int) -> tuple[float, float, float]:
    """(steps/s, Newton iterations per step, seconds per quasi-static move) of one run."""
    rng = np.random.default_rng(seed)
    hose = GedsHose(HoseParams(n_ctrl=n_ctrl), robot_u=(0.25, 0.5, 0.75, 1.0))
    start, targets0 = hose.x.copy(), hose.targets.copy()
    chunk = 200
    iters = 0
    t0 = time.perf_counter()
    for _ in range(n_steps // chunk):
        hose.targets = hose.targets + CELL * ACTION_DELTAS[rng.integers(0, 4, 4)]
        iters += hose.step(1e-3, chunk)
    wall = time.perf_counter() - t0
    hose.x[:], hose.v[:], hose.targets = start, 0.0, targets0
    moves = 20
    t0 = time.perf_counter()
    for _ in range(moves):
        hose.targets = hose.targets + CELL * ACTION_DELTAS[rng.integers(0, 4, 4)]
        hose.solve_static()
    static = (time.perf_counter() - t0) / moves
    steps = (n_steps // chunk) * chunk
    return steps / wall, iters / steps, static


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000, help="steps of 1 ms per run")
    ap.add_argument("--runs", type=int, default=5, help="runs per size (median reported)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 32])
    args = ap.parse_args()
    t0 = time.perf_counter()
    one_run(8, 200, 0)  # compile (or load the numba cache)
    compile_s = time.perf_counter() - t0
    out = {
        "benchmark": "geds_steps_per_second",
        "dt_s": 1e-3,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "warmup_s": compile_s,
        "steps_per_run": args.steps,
        "runs": args.runs,
        "sizes": {},
    }
    for n in args.sizes:
        res = [one_run(n, args.steps, seed) for seed in range(args.runs)]
        out["sizes"][str(n)] = {
            "steps_per_s_median": statistics.median(r[0] for r in res),
            "steps_per_s_runs": [r[0] for r in res],
            "newton_iterations_per_step": statistics.mean(r[1] for r in res),
            "real_time_factor": statistics.median(r[0] for r in res) * 1e-3,
            "quasi_static_move_s_median": statistics.median(r[2] for r in res),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

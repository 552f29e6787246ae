"""Throughput, memory and scaling with N of every learner: D-RR-QL (with and without MSAV) and
the joint-action baselines (Team-QL, D-QL, Coordinated RL, hysteretic Q-learning).

Prints one JSON object:

- ``compile_seconds``: per learner, the first kernel call in this process (numba compile, or a
  load from numba's on-disk cache when it is warm), apart from every timing below;
- ``throughput``: training on the paper's task (N = 4), local moves per second (a joint step
  counts N), the median of ``--repeats`` runs of ``--episodes`` episodes from a fresh learner
  (the τ schedule of n_e = 10^4, so these are the early, most exploratory episodes);
- ``memory_n4``: after those episodes, bytes per visited state — allocated (``nbytes`` over the
  distinct states, capacity and fixed arrays included) and the payload one more state costs;
- ``scaling``: N = 2 … ``--max-n`` robots in a line from the source (cells (0, 2k)), goal
  (−2, −2), L = 4, ``--scaling-episodes`` episodes of at most 100 cycles: nanoseconds per local
  move (median of ``--repeats``) and table memory. A case stops early once its tables pass
  ``--memory-cap`` MB (Team-QL at large N: 5^N values per state); the JSON says so.

Run: ``python benchmarks/bench_learners.py [--plot scaling.png]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

from drrql import HoseTask
from drrql.config import RunConfig
from drrql.learners import registry
from drrql.protocol import make_learner, warm_up

LEARNERS = registry.learner_names()
CHUNK = 500  # episodes between memory checks (and kernel calls)


def distinct_states(learner) -> int:
    """Distinct state codes over every owner's table (D-RR-QL robots keep rows of their own)."""
    table = learner.table
    keys = [table.visited_keys(o) for o in range(table.owners)]
    return int(np.unique(np.concatenate(keys)).size) if keys else 0


def row_bytes(learner) -> int:
    """Payload bytes a newly visited state costs when every owner gets a row for it."""
    if hasattr(learner, "row_bytes"):
        return int(learner.row_bytes())
    t = learner.table
    if isinstance(getattr(t, "row_bytes", None), int):  # RowTable: one interleaved record per row
        return t.owners * t.row_bytes
    return sum(
        t.owners * int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        for shape, dt, _ in t.specs.values()
    )


def run_once(config: RunConfig, episodes: int, seed: int, memory_cap: int) -> dict:
    """Train a fresh learner for ``episodes`` (in chunks, stopping past ``memory_cap`` bytes)."""
    learner = make_learner(config)
    rng = np.random.default_rng(seed)
    done, seconds, capped = 0, 0.0, False
    while done < episodes:
        stop = min(episodes, done + CHUNK)
        t0 = time.perf_counter()
        learner.train(done, stop, rng)
        seconds += time.perf_counter() - t0
        done = stop
        if learner.table.nbytes() > memory_cap and done < episodes:
            capped = True
            break
    states = distinct_states(learner)
    return {
        "episodes": done,
        "capped": capped,
        "seconds": seconds,
        "local_moves": learner.local_moves,
        "states": states,
        "nbytes": int(learner.nbytes()),
        "table_bytes": int(learner.table.nbytes()),
        "row_bytes": row_bytes(learner),
        "tip_cells": learner.tip_cells,
    }


def measure(config: RunConfig, episodes: int, repeats: int, memory_cap: int) -> dict:
    runs = [run_once(config, episodes, seed, memory_cap) for seed in range(repeats)]
    rates = [r["local_moves"] / r["seconds"] for r in runs if r["seconds"] > 0]
    ns = [1e9 * r["seconds"] / r["local_moves"] for r in runs if r["local_moves"]]
    last = runs[-1]
    n = config.task.n_robots
    return {
        "n_robots": n,
        "episodes": last["episodes"],
        "capped_by_memory": any(r["capped"] for r in runs),
        "local_moves_per_s": statistics.median(rates),
        "local_moves_per_s_runs": rates,
        "ns_per_local_move": statistics.median(ns),
        "ns_per_joint_step_or_cycle": n * statistics.median(ns),
        "local_moves": last["local_moves"],
        "visited_states": last["states"],
        "tip_cells": last["tip_cells"],
        "learner_bytes": last["nbytes"],
        "table_bytes": last["table_bytes"],
        "bytes_per_state_allocated": last["nbytes"] / max(1, last["states"]),
        "payload_bytes_per_state": last["row_bytes"],
    }


def scaling_task(n: int) -> HoseTask:
    half = max(9, 2 * n + 1)
    return HoseTask(
        half_width=half,
        start=tuple((0, 2 * k) for k in range(1, n + 1)),
        goal=(-2, -2),
        max_segment=4.0,
        max_cycles=100,
    )


def plot(scaling: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, cases in scaling.items():
        ns = [c["n_robots"] for c in cases]
        ax1.plot(ns, [c["ns_per_local_move"] for c in cases], "o-", label=name)
        ax2.plot(ns, [c["payload_bytes_per_state"] for c in cases], "o-", label=name)
    ax1.set(xlabel="robots N", ylabel="ns per local move", yscale="log", title="time per move")
    ax2.set(xlabel="robots N", ylabel="bytes per visited state", yscale="log", title="table memory")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xticks(sorted({c["n_robots"] for cases in scaling.values() for c in cases}))
    ax1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000, help="episodes per throughput run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (median reported)")
    parser.add_argument("--scaling-episodes", type=int, default=5000)
    parser.add_argument("--max-n", type=int, default=6)
    parser.add_argument("--memory-cap", type=float, default=256.0, help="MB per table")
    parser.add_argument("--learners", nargs="*", default=list(LEARNERS))
    parser.add_argument("--plot", metavar="PATH", help="plot the scaling to this file")
    args = parser.parse_args()
    cap = int(args.memory_cap * 2**20)

    out: dict = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "notes": [
            "local moves: a joint step of N robots counts N; D-RR-QL moves one robot per step",
            "compile_seconds: first call in this process (numba compile or on-disk cache load)",
            "visited_states: distinct state codes over all owners' tables; D-RR-QL robot i keeps "
            "rows only for states where it acted, the joint learners give every owner a row",
            "payload_bytes_per_state: payload of one row in every owner's table (hash index and "
            "spare capacity excluded); D-RR-QL's row holds Q (40 B), flags (1 B) and the learned "
            "model for composition (80 B deterministic) per robot",
            "bytes_per_state_allocated: every array the learner holds (capacity, vetoes, index "
            "included) over visited_states",
        ],
        "compile_seconds": {},
        "throughput": {},
        "memory_n4": {},
        "scaling": {},
    }
    paper = {name: RunConfig.from_overrides({"learner": name}) for name in args.learners}
    for name, config in paper.items():
        out["compile_seconds"][name] = warm_up(config)
    for name, config in paper.items():
        m = measure(config, args.episodes, args.repeats, cap)
        out["throughput"][name] = {
            k: m[k]
            for k in ("episodes", "local_moves_per_s", "local_moves_per_s_runs", "local_moves")
        }
        out["memory_n4"][name] = {
            k: m[k]
            for k in (
                "visited_states",
                "learner_bytes",
                "bytes_per_state_allocated",
                "payload_bytes_per_state",
                "tip_cells",
            )
        }
    for name in args.learners:
        cases = []
        for n in range(2, args.max_n + 1):
            task = scaling_task(n)
            config = RunConfig(task=task).with_overrides(
                {"learner": name, "episodes": args.scaling_episodes}
            )
            warm_up(config)
            cases.append(measure(config, args.scaling_episodes, args.repeats, cap))
            if cases[-1]["capped_by_memory"]:
                out["notes"].append(
                    f"{name} N={n}: stopped after {cases[-1]['episodes']} of "
                    f"{args.scaling_episodes} episodes, tables past {args.memory_cap:g} MB"
                )
        out["scaling"][name] = cases
    if args.plot:
        plot(out["scaling"], args.plot)
        out["plot"] = args.plot
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

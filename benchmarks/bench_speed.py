"""Training speed against the plain C loop of the same rules, and memory per visited state.

The yardstick is ``../shared/cref/hose_ql.c`` (read its header): communication-free round-robin
Q-learning on the paper's task, no vetoes, no traces, Soft-Max at a constant τ = 1, α = 0.1,
γ = 0.9, episodes cut at 1600 local moves, dense float32 tables over the 49^4 offset codes. It is
built into a temporary folder when that folder is present, and skipped otherwise.

drrql mirrors that configuration (``tau0 = tau_min = 1``, paper preset, 400 cycles); it also keeps
what the C loop does not (float64 Q, the learned model for composition, the tip-cell record).

Every rate is **CPU time** of the training call (``time.process_time``; for the C loop the
children's rusage of a long run minus a short one, so its allocation and zeroing of 461 MB cancel
out), which makes the ratio robust to other work on a shared machine. Cases are interleaved,
``--repeats`` times, and the medians are compared.

Cases: ``drrql`` (no vetoes) under ``paper``; ``drrql-msav`` under ``authors-code`` (τ = 1 as
well); ``drrql-plus`` (its cost per real move, backups included). Memory: after a longer run,
payload bytes per row and allocated bytes per visited state (index included).

Run: ``python benchmarks/bench_speed.py > docs/benchmarks/speed.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from drrql.config import RunConfig
from drrql.protocol import make_learner, warm_up

CREF = Path(__file__).resolve().parents[2] / "shared" / "cref"
MIRROR = {"tau0": 1.0, "tau_min": 1.0}
CASES = {
    "drrql": ("paper", {}),
    "drrql-msav": ("authors-code", {}),
    "drrql-plus": ("paper", {}),
}


def build_cref(folder: Path) -> Path | None:
    """The C loop's binary built into ``folder``, or None when the sources are absent."""
    if not (CREF / "hose_ql.c").exists() or shutil.which("cc") is None:
        return None
    exe = folder / "hose_ql"
    subprocess.run(
        ["cc", "-O2", "-march=x86-64", "-o", str(exe), str(CREF / "hose_ql.c"), "-lm"], check=True
    )
    return exe


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def c_rate(exe: Path, short: int, long: int, seed: int) -> dict:
    """C loop local moves per CPU second: (long − short) moves over the CPU time difference."""
    seconds = []
    reports = []
    for steps in (short, long):
        t0 = children_cpu()
        out = subprocess.run([str(exe), str(steps), str(seed)], capture_output=True, check=True)
        seconds.append(children_cpu() - t0)
        reports.append(json.loads(out.stdout.decode().splitlines()[0]))
    return {
        "local_moves_per_cpu_s": (long - short) / max(1e-9, seconds[1] - seconds[0]),
        "self_reported_wall_moves_per_s": reports[1]["steps_per_s"],
        "mean_episode_moves": reports[1]["mean_len"],
    }


def config_of(name: str, episodes: int) -> RunConfig:
    preset, extra = CASES[name]
    return RunConfig.from_overrides(
        {"learner": name, "episodes": episodes, **MIRROR, **extra}, preset=preset
    )


def drrql_rate(name: str, episodes: int, seed: int) -> dict:
    learner = make_learner(config_of(name, episodes))
    rng = np.random.default_rng(seed)
    t0 = time.process_time()
    w0 = time.perf_counter()
    learner.train(0, episodes, rng)
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    moves = learner.local_moves
    return {
        "local_moves_per_cpu_s": moves / cpu,
        "ns_per_local_move_cpu": 1e9 * cpu / moves,
        "local_moves": moves,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "episodes": episodes,
    }


def memory(name: str, episodes: int) -> dict:
    learner = make_learner(config_of(name, episodes))
    learner.train(0, episodes, np.random.default_rng(0))
    table = learner.table
    rows = int(table.size.sum())
    keys = [table.visited_keys(o) for o in range(table.owners)]
    states = int(np.unique(np.concatenate(keys)).size)
    row_bytes = getattr(table, "row_bytes", None)
    if row_bytes is None:
        row_bytes = sum(
            int(np.prod(shape, dtype=np.int64)) * dt.itemsize
            for shape, dt, _ in table.specs.values()
        )
    return {
        "episodes": episodes,
        "rows": rows,
        "distinct_states": states,
        "row_bytes": int(row_bytes),
        "table_bytes": int(table.nbytes()),
        "learner_bytes": int(learner.nbytes()),
        "bytes_per_row_allocated": table.nbytes() / max(1, rows),
        "bytes_per_state_allocated": learner.nbytes() / max(1, states),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200_000, help="episodes per drrql run")
    parser.add_argument(
        "--msav-episodes", type=int, default=5_000, help="authors-code episodes run to 1600 moves"
    )
    parser.add_argument("--plus-episodes", type=int, default=2_000)
    parser.add_argument("--c-moves", type=int, default=10_000_000, help="C moves (long − short)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--memory-episodes", type=int, default=200_000, help="drrql")
    parser.add_argument("--msav-memory-episodes", type=int, default=20_000)
    parser.add_argument("--learners", nargs="*", default=list(CASES))
    args = parser.parse_args()

    out: dict = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "notes": [
            "rates are local moves per CPU second of the training call (process_time), medians "
            "over interleaved repeats; the C loop's from rusage of a long run minus a short one",
            "config mirrored from hose_ql.c: paper task, communication-free, no traces, "
            "Soft-Max at constant tau = 1, alpha 0.1, gamma 0.9, 400 cycles",
        ],
        "compile_seconds": {},
        "c_loop": None,
        "learners": {},
        "ratio_to_c": {},
        "memory_n4": {},
    }
    for name in args.learners:
        out["compile_seconds"][name] = warm_up(config_of(name, args.episodes))
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_cref(Path(tmp))
        runs: dict[str, list[dict]] = {name: [] for name in args.learners}
        c_runs: list[dict] = []
        for rep in range(args.repeats):
            for name in args.learners:
                eps = {"drrql-plus": args.plus_episodes, "drrql-msav": args.msav_episodes}.get(
                    name, args.episodes
                )
                runs[name].append(drrql_rate(name, eps, rep))
            if exe is not None:
                c_runs.append(c_rate(exe, 2_000_000, 2_000_000 + args.c_moves, rep))
    c_median = None
    if c_runs:
        c_median = statistics.median(r["local_moves_per_cpu_s"] for r in c_runs)
        out["c_loop"] = {
            "source": str(CREF / "hose_ql.c"),
            "local_moves_per_cpu_s": c_median,
            "runs": c_runs,
        }
    else:
        out["notes"].append(f"C loop skipped: {CREF} not present")
    for name, rs in runs.items():
        rate = statistics.median(r["local_moves_per_cpu_s"] for r in rs)
        out["learners"][name] = {
            "preset": CASES[name][0],
            "local_moves_per_cpu_s": rate,
            "ns_per_local_move_cpu": 1e9 / rate,
            "microseconds_per_real_move_cpu": 1e6 / rate,
            "runs": rs,
        }
        if c_median:
            out["ratio_to_c"][name] = rate / c_median
    for name in args.learners:
        if name != "drrql-plus":
            eps = args.msav_memory_episodes if name == "drrql-msav" else args.memory_episodes
            out["memory_n4"][name] = memory(name, eps)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

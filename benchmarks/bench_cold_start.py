"""Where a cold first ``drrql train`` spends its compile time.

Runs in a child process with an empty numba cache (``NUMBA_CACHE_DIR`` set to a fresh temporary
folder, so nothing is loaded from disk): imports drrql, then runs the protocol's warm-up for one
learner (one training episode and one evaluation of each policy: every kernel that ``drrql
train`` calls). numba's compile events give the time of every dispatcher compiled, outermost
first; the JSON lists the total, the import, and the top functions by their own (exclusive)
compile time. A second child with the now-warm cache gives the time to load from disk.

Wall and CPU seconds are both given: on a shared machine the CPU seconds are the fair number.

With ``--task geds``, the child runs two training episodes of ``drrql train --task geds`` and
one evaluation of each policy instead: every kernel a GEDS run calls.

Run: ``python benchmarks/bench_cold_start.py [--learner drrql-msav] [--task geds] >
docs/benchmarks/cold_start.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time, resource
t0 = time.perf_counter(); c0 = time.process_time()
from numba.core import event
records = []
class Listener(event.Listener):
    def __init__(self):
        self.stack = []
    def on_start(self, ev):
        self.stack.append((time.perf_counter(), ev.data["dispatcher"]))
    def on_end(self, ev):
        start, disp = self.stack.pop()
        records.append({"name": f"{disp.py_func.__module__}.{disp.py_func.__qualname__}",
                        "seconds": time.perf_counter() - start, "depth": len(self.stack)})
listener = Listener()
event.register("numba:compile", listener)
import tempfile
import drrql  # noqa
from drrql.config import RunConfig
from drrql.protocol import warm_up
t_import = time.perf_counter() - t0; c_import = time.process_time() - c0
learner, preset, task = sys.argv[1:4]
w0 = time.perf_counter(); wc0 = time.process_time()
if task == "geds":  # two GEDS training episodes and one evaluation of each policy
    from drrql.cli import main
    with tempfile.TemporaryDirectory() as out:
        main(["train", "--task", "geds", "--learner", learner, "--preset", preset,
              "--episodes", "2", "--no-progress", "--out", out + "/run",
              "eval_every=2", "eval_start=2", "eval_episodes=1"])
else:
    warm_up(RunConfig.from_overrides({"learner": learner}, preset=preset))
print(json.dumps({"import_wall_s": t_import, "import_cpu_s": c_import,
                  "warm_up_wall_s": time.perf_counter() - w0,
                  "warm_up_cpu_s": time.process_time() - wc0, "compiles": records}))
"""


def child(learner: str, preset: str, task: str, cache_dir: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, learner, preset, task],
        env=env,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise RuntimeError(f"the timed child failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def exclusive(compiles: list[dict]) -> list[dict]:
    """Own compile time of each record: its time less that of the compiles nested in it.

    Events end innermost first; a record at depth d owns every following-in-end-order record of
    depth d + 1 that ended before it (since its previous sibling)."""
    own = []
    pending: dict[int, float] = {}
    for rec in compiles:
        d = rec["depth"]
        inner = pending.pop(d + 1, 0.0)
        own.append({**rec, "own_seconds": rec["seconds"] - inner})
        pending[d] = pending.get(d, 0.0) + rec["seconds"]
    return own


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learner", default="drrql-msav")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--task", choices=("grid", "geds"), default="grid")
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        cold = child(args.learner, args.preset, args.task, cache)
        warm = child(args.learner, args.preset, args.task, cache)
    own = sorted(exclusive(cold["compiles"]), key=lambda r: -r["own_seconds"])
    out = {
        "learner": args.learner,
        "preset": args.preset,
        "task": args.task,
        "cold": {k: v for k, v in cold.items() if k != "compiles"},
        "cold_functions_compiled": len(cold["compiles"]),
        "cold_compile_seconds_total": sum(
            r["seconds"] for r in cold["compiles"] if r["depth"] == 0
        ),
        "cold_top_own_seconds": [
            {"name": r["name"], "own_seconds": round(r["own_seconds"], 3)} for r in own[: args.top]
        ],
        "warm_cache": {k: v for k, v in warm.items() if k != "compiles"},
        "notes": [
            "cold: empty NUMBA_CACHE_DIR; warm: the same folder once filled (load from disk)",
            "own_seconds: a dispatcher's compile time less that of the dispatchers it compiled "
            "in turn (inline='always' callees are part of their caller's)",
        ],
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

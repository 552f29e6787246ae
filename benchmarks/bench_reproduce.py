"""The whole paper from scratch: ``drrql reproduce`` (exp1 + exp2, figures, reports, optimum).

Runs ``python -m drrql reproduce`` into a temporary folder with an empty numba cache
(``NUMBA_CACHE_DIR``), as on a fresh install, unless ``--warm``; prints JSON: the wall time of the
command, each experiment's time as the command reports it, and the largest resident set of any
of its processes (``ru_maxrss`` of the waited-for children).

Run: ``python benchmarks/bench_reproduce.py --out docs/benchmarks/reproduce.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from drrql.atomic import atomic_write
from drrql.results.run_folder import git_revision

EXPERIMENT_LINE = re.compile(r"^(\w+): (\d+) runs in .* \((\d+) s\)$")


def run_reproduce(folder: Path, warm: bool) -> dict:
    """One ``drrql reproduce`` into ``folder``: its timings and peak memory."""
    env = dict(os.environ)
    if not warm:
        env["NUMBA_CACHE_DIR"] = str(folder / "numba-cache")
    command = [sys.executable, "-m", "drrql", "reproduce", "--out", str(folder / "paper")]
    t0 = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    experiments = {}
    for line in done.stdout.splitlines():
        match = EXPERIMENT_LINE.match(line.strip())
        if match:
            experiments[match[1]] = {"runs": int(match[2]), "seconds": int(match[3])}
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {
        "wall_seconds": wall,
        "experiments": experiments,
        "peak_resident_mb": peak_kb / 1024,
        "numba_cache": "warm (the installed one)" if warm else "empty (compiled from scratch)",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm", action="store_true", help="use numba's existing cache")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        measured = run_reproduce(Path(tmp), args.warm)
    report = {
        "command": "drrql reproduce --out <tmp>/paper",
        "git_revision": git_revision(),
        "machine": {
            "python": platform.python_version(),
            "cores": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
        },
        "target_seconds": 300,
        **measured,
    }
    text = json.dumps(report, indent=1) + "\n"
    print(text, end="")
    if args.out is not None:
        atomic_write(args.out, text)


if __name__ == "__main__":
    main()

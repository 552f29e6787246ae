"""Golden hashes of every learner's evaluations.csv and tip_cells.csv (and of a resumed run's).

Trains every registered learner for ``--episodes`` episodes at seeds 0 and 1 under the ``paper``
and ``authors-code`` presets (plus slip cases for D-RR-QL), evaluating every ``--every``
episodes, and prints one JSON object {case: sha256 of evaluations.csv + tip_cells.csv}. Run it
with two revisions of the package and compare: a speed change must leave every hash alone.

    python benchmarks/golden_results.py > /tmp/new.json
    PYTHONPATH=/tmp/perf-base/src python benchmarks/golden_results.py > /tmp/base.json
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import tempfile
from pathlib import Path

from drrql.config import RunConfig
from drrql.errors import ConfigError, TrainingStoppedError
from drrql.learners import registry
from drrql.protocol import train
from drrql.results import evaluations_csv, tip_cells_csv


def cases(episodes: int, every: int) -> dict[str, dict]:
    out = {}
    for name in registry.learner_names():
        for preset in ("paper", "authors-code"):
            for seed in (0, 1):
                out[f"{name}/{preset}/s{seed}"] = {
                    "learner": name,
                    "preset": preset,
                    "seed": seed,
                    "fields": {},
                }
    for name in ("drrql-msav", "drrql", "centralized", "drrql-comm"):
        out[f"{name}/paper/slip/s0"] = {
            "learner": name,
            "preset": "paper",
            "seed": 0,
            "fields": {"slip": 0.1},
        }
    for case in out.values():
        case["fields"] = {
            "episodes": episodes,
            "eval_start": every,
            "eval_every": every,
            **case["fields"],
        }
    return out


def digest(result) -> str:
    text = evaluations_csv(result) + "\n--\n" + tip_cells_csv(result)
    return hashlib.sha256(text.encode()).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("--only", nargs="*", help="learner names (default: all)")
    args = parser.parse_args()
    out: dict[str, str] = {}
    for key, case in cases(args.episodes, args.every).items():
        if args.only and case["learner"] not in args.only:
            continue
        fields = {"learner": case["learner"], **case["fields"]}
        try:
            config = RunConfig.from_overrides(fields, preset=case["preset"])
        except ConfigError:  # drrql-comm under authors-code: no traces without every TD error
            config = RunConfig.from_overrides({**fields, "lam": 0.0}, preset=case["preset"])
        out[key] = digest(train(config, case["seed"], progress=False))
        if case["learner"].startswith("drrql") and case["seed"] == 0 and "slip" not in key:
            out[key + "/resumed"] = resumed_digest(config, 2 * args.every)
    print(json.dumps(out, indent=1, sort_keys=True))


def resumed_digest(config: RunConfig, every: int) -> str:
    """The digest of a run stopped after its third batch, then resumed from its checkpoint."""
    with tempfile.TemporaryDirectory() as tmp:
        ck = Path(tmp) / "ck.npz"
        with contextlib.suppress(TrainingStoppedError):
            train(config, 0, progress=False, checkpoint=ck, checkpoint_every=every,
                  should_stop=_stop_after(3))  # fmt: skip
        return digest(train(config, 0, progress=False, checkpoint=ck, checkpoint_every=every))


def _stop_after(calls: int):
    count = {"n": 0}

    def should_stop() -> bool:
        count["n"] += 1
        return count["n"] > calls

    return should_stop


if __name__ == "__main__":
    main()

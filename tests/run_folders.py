"""Test helper: an experiment folder trained here — experiment.json listing the entries and one
run folder per entry written by drrql.results.write_run (the first ``trained`` entries only, so
that a listed run can be missing)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from drrql.config import RunConfig
from drrql.protocol import train
from drrql.results import write_run


def write_experiment(
    root: Path, name: str, entries: list[dict[str, Any]], trained: int | None = None, **top: Any
) -> Path:
    """Entries: run_id, label, preset, learner, episodes, seed, overrides (flat fields)."""
    root.mkdir(parents=True)
    (root / "experiment.json").write_text(json.dumps({"name": name, **top, "runs": entries}))
    for entry in entries[:trained]:
        t0 = time.perf_counter()
        result = train(
            RunConfig.from_overrides(entry["overrides"], preset=entry["preset"]),
            entry["seed"],
            progress=False,
        )
        meta = {k: entry[k] for k in ("run_id", "label", "preset")}
        write_run(
            root / "runs" / entry["run_id"],
            result,
            time.perf_counter() - t0,
            extra={"experiment": {"name": name, **meta}},
        )
    return root

"""``drrql deploy``: a trained run's composed joint policy (Eq. 15) played by a team.

Each robot process loads only its own part of the run's tables.npz; at every joint step robot
1 picks its action from the observed state, sends its predicted next states with their
probabilities to robot 2, and so on (the composition messages); all N actions go to the
environment, which applies them at once and broadcasts the new state and reward. The episode
is written as a GIF and every message of it as a CSV row (time, sender, receiver, kind, step,
bytes); ``deploy.json`` sums it up.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write
from ..config import RunConfig
from ..constants import OUTCOME_NAMES
from ..npzio import load_npz
from .messages import baton_of
from .team import WORLD, DistributedLearner, Team

LOG_COLUMNS = ("time_s", "src", "dst", "kind", "episode", "step", "bytes")


def deploy(
    run_dir: str | Path,
    out: str | Path,
    *,
    agents: str = "processes",
    address: str | None = None,
    seed: int | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Play ``run_dir``'s composed policy once with one process per robot; write
    ``episode.gif``, ``messages.csv`` and ``deploy.json`` into ``out``; returns the summary."""
    from ..render.files import episode_frames, save_gif
    from ..results import read_manifest, verify_run

    run_dir, out = Path(run_dir), Path(out)
    verify_run(run_dir)
    manifest = read_manifest(run_dir)
    config = RunConfig.from_dict(manifest["config"])
    arrays = load_npz(run_dir / "tables.npz")
    steps = max_steps or config.learner.eval_cycles
    rng = np.random.default_rng(manifest["seed"] if seed is None else seed)
    team = Team(config, agents=agents, address=address)
    try:
        DistributedLearner(team).load_state_arrays(arrays)
        members = [WORLD, *team.robot_names]
        team.set_logging(members, True)
        _, (ret, outcome, length, moves) = team.run_job(
            "evaluate",
            {"policy": "composed", "max_cycles": steps},
            baton_of(rng.bit_generator.state),
        )
        log = sorted(team.set_logging(members, False))
    finally:
        team.close()
    out.mkdir(parents=True, exist_ok=True)
    task = config.task
    frames = episode_frames(task, [np.array(m) for m in moves], mode="joint")
    save_gif(task, frames, out / "episode.gif", title="deploy (composed by messages)")
    t0 = log[0][0] if log else 0.0
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(LOG_COLUMNS)
    kinds: dict[str, int] = {}
    for when, src, dst, kind, _job, episode, step, size in log:
        writer.writerow([f"{when - t0:.6f}", src, dst, kind, episode, step, size])
        kinds[kind] = kinds.get(kind, 0) + 1
    atomic_write(out / "messages.csv", buf.getvalue())
    summary = {
        "run": str(run_dir),
        "agents": agents,
        "robots": task.n_robots,
        "outcome": OUTCOME_NAMES[outcome],
        "joint_steps": int(length),
        "return": float(ret),
        "messages": dict(sorted(kinds.items())),
        "compose_per_joint_action": round(kinds.get("compose", 0) / max(length, 1), 6),
        "bytes": int(sum(row[7] for row in log)),
        "agreed_order": list(team.committed_order),
    }
    atomic_write(out / "deploy.json", json.dumps(summary, indent=2) + "\n")
    return summary

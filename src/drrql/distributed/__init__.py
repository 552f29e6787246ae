"""The distributed learner: one process per robot and one for the environment (docs/distributed.md).

- :mod:`.messages` — the typed messages, their counts and the gate that rejects duplicate, late
  and out-of-turn ones;
- :mod:`.transport` — :mod:`multiprocessing.connection` endpoints (Unix sockets or TCP);
- :mod:`.robot_kernel` — one robot's share of the compiled D-RR-QL loop;
- :mod:`.robot`, :mod:`.world` — the robot and environment processes;
- :mod:`.plus_robot` — a drrql-plus robot process (its own model, sweeps and vetoes);
- :mod:`.agreement` — the turn-order agreement;
- :mod:`.team` — the coordinator: processes or Ray actors, failure detection, restarts;
- :mod:`.deploy` — a trained run's composed policy played by messages only.

:func:`train_distributed` is :func:`drrql.protocol.train` on a team: for the same config and
seed it gives the inline run's results exactly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .team import (
    BACKENDS,
    DistributedError,
    DistributedLearner,
    RobotFailedError,
    Team,
    check_distributable,
)

__all__ = [
    "BACKENDS",
    "DistributedError",
    "DistributedLearner",
    "RobotFailedError",
    "Team",
    "check_distributable",
    "train_distributed",
]


def train_distributed(
    config: Any,
    seed: int,
    *,
    agents: str = "processes",
    address: str | None = None,
    restart: bool = False,
    workdir: str | Path | None = None,
    heartbeat: float = 0.1,
    timeout: float = 2.0,
    faults: dict[str, dict[str, Any]] | None = None,
    on_job: Any = None,
    **protocol: Any,
) -> tuple[Any, dict[str, Any]]:
    """Train ``config`` on ``seed`` with one process (``processes``) or Ray actor (``ray``) per
    robot; returns (the RunResult, the manifest entries ``agents``, ``messages``,
    ``agreed_order`` and ``agreement``). ``protocol``: the keyword arguments of
    :func:`drrql.protocol.train` (checkpoint, checkpoint_every, progress, ...)."""
    from ..protocol import train

    team = Team(
        config, agents=agents, address=address, restart=restart, workdir=workdir,
        heartbeat=heartbeat, timeout=timeout, faults=faults, on_job=on_job,
    )  # fmt: skip
    learners: list[DistributedLearner] = []

    def factory(cfg: Any) -> DistributedLearner:
        if learners:  # a fresh start after an unusable checkpoint: empty tables again
            learners[0].load_state_arrays(learners[0].template)
        else:
            learners.append(DistributedLearner(team))
        return learners[0]

    try:
        result = train(config, seed, learner_factory=factory, **protocol)
        learner = learners[0]
        learner.state_arrays()  # collected now, while the team runs
        extra = {
            "agents": agents,
            "messages": learner.messages(),
            "agreed_order": list(team.committed_order),
            "agreement": learner.agreement(),
        }
    finally:
        team.close()
    return result, extra

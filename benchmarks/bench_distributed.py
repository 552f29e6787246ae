"""Messages and throughput of the distributed learner (one process per robot) against inline.

For N = 2 … ``--max-n`` robots in a line from the source (cells (0, 2k), goal (−2, −2), as in
bench_learners.py), the communication-free learner (drrql-msav) and the communicating one
(drrql-comm) are trained for ``--episodes`` episodes of at most ``--cycles`` cycles with
``--agents processes``, evaluated once with both greedy policies, and checked byte for byte
against the inline run. Recorded per case:

- messages per local move by kind (training), robot-to-robot messages per local move (turn
  hand-over, value) and value messages alone (the paper: 0 communication-free, 1 communicating);
- compose messages per composed joint action (the paper: O(N); measured N − 1) and all
  messages per joint action;
- bytes per training episode;
- ``throughput`` (N = 4, drrql-msav, ``--throughput-episodes`` episodes): local moves per
  second inline (the best of three runs) and with processes (and ``--ray``: Ray actors),
  training time only, after start-up; the slowdown and the time per message sent;
- ``throughput_drrql_plus``: the same for drrql-plus (``--plus-episodes`` episodes), whose
  robots also sweep their own models on their turns.

A ping-pong between two
endpoints measures the transport's one-way latency, which bounds a local move from below: a
move is three messages in sequence (action → environment, observation → robots, turn → next).

Run: ``python benchmarks/bench_distributed.py --out docs/benchmarks/distributed.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

from drrql.config import RunConfig
from drrql.distributed import train_distributed
from drrql.distributed.transport import Endpoint
from drrql.protocol import train
from drrql.results import write_run

RUN_FILES = ("tables.npz", "evaluations.csv", "tip_cells.csv")


def line_config(learner: str, n: int, episodes: int, cycles: int) -> RunConfig:
    return RunConfig.from_overrides(
        {
            "learner": learner,
            "half_width": max(9, 2 * n + 1),
            "start": tuple((0, 2 * k) for k in range(1, n + 1)),
            "goal": (-2, -2),
            "max_cycles": cycles,
            "episodes": episodes,
            "eval_every": episodes,
            "eval_start": episodes,
        }
    )


def same_files(a: Path, b: Path) -> bool:
    return all((a / f).read_bytes() == (b / f).read_bytes() for f in RUN_FILES)


def case(learner: str, n: int, episodes: int, cycles: int, agents: str) -> dict[str, Any]:
    config = line_config(learner, n, episodes, cycles)
    root = Path(tempfile.mkdtemp(prefix="bench-dist-"))
    inline = train(config, 0)
    write_run(root / "inline", inline, 0.0)
    t0 = time.perf_counter()
    result, extra = train_distributed(config, 0, agents=agents)
    wall = time.perf_counter() - t0
    write_run(root / "team", result, wall, extra=extra)
    training = extra["messages"]["training"]
    composed = extra["messages"]["composed_evaluation"]
    moves = result.local_moves
    sent = sum(training["messages"].values())
    out = {
        "learner": learner,
        "robots": n,
        "agents": agents,
        "identical_to_inline": same_files(root / "inline", root / "team"),
        "local_moves": moves,
        "messages_per_local_move": training["per_local_move"],
        "robot_to_robot_per_local_move": training["robot_to_robot_per_local_move"],
        "value_messages_per_local_move": training["value_messages_per_local_move"],
        "bytes_per_training_episode": training["bytes_per_episode"],
        "compose_messages_per_joint_action": composed["compose_messages_per_joint_action"],
        "messages_per_joint_action": composed["per_joint_action"],
        "messages_sent_in_training": sent,
        "train_seconds": round(result.train_seconds, 3),
        "team_wall_seconds_with_start_up": round(wall, 2),
    }
    return out


def throughput(learner: str, episodes: int, cycles: int, backends: list[str]) -> dict[str, Any]:
    """Local moves per second of N = 4 ``learner``: inline (best of 3) and each backend."""
    config = line_config(learner, 4, episodes, cycles)
    runs = [train(config, 0) for _ in range(3)]
    inline = min(r.train_seconds for r in runs)
    moves = runs[0].local_moves
    out: dict[str, Any] = {
        "robots": 4,
        "episodes": episodes,
        "local_moves": moves,
        "inline_local_moves_per_s": round(moves / inline, 1),
    }
    for agents in backends:
        one = case(learner, 4, episodes, cycles, agents)
        seconds = one["train_seconds"]
        out[agents] = {
            "identical_to_inline": one["identical_to_inline"],
            "local_moves_per_s": round(moves / seconds, 1),
            "slowdown": round(seconds / inline, 1),
            "microseconds_per_local_move": round(1e6 * seconds / moves, 1),
            "microseconds_per_message": round(1e6 * seconds / one["messages_sent_in_training"], 1),
            "wall_seconds_with_start_up": one["team_wall_seconds_with_start_up"],
        }
    return out


def _echo(address: str, key: bytes, coordinator: str, count: int) -> None:
    ep = Endpoint("echo", address, key)
    ep.directory["main"] = coordinator
    for _ in range(count + 1):
        msg = ep.recv()
        assert msg is not None
        ep.send("main", ep.make("turn", 0, 0, msg.step, msg.body))
    time.sleep(0.2)


def ping_pong(count: int = 2000) -> dict[str, float]:
    """Round trips between two processes' endpoints (Unix sockets): the one-way latency."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-pp-"))
    key = os.urandom(16)
    main = Endpoint("main", str(tmp / "main.sock"), key)
    proc = mp.get_context("spawn").Process(
        target=_echo, args=(str(tmp / "echo.sock"), key, main.address, count), daemon=True
    )
    proc.start()
    main.directory["echo"] = str(tmp / "echo.sock")
    baton = ("PCG64", 2**127, 2**126 + 1, 0, 0)
    main.send("echo", main.make("turn", 0, 0, -1, baton))  # connect both ways first
    main.recv(timeout=60)
    t0 = time.perf_counter()
    for step in range(count):
        main.send("echo", main.make("turn", 0, 0, step, baton))
        main.recv(timeout=10)
    seconds = time.perf_counter() - t0
    proc.join(timeout=5)
    main.close()
    return {"round_trips": count, "one_way_microseconds": round(1e6 * seconds / (2 * count), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--max-n", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--throughput-episodes", type=int, default=400)
    ap.add_argument("--plus-episodes", type=int, default=100)
    ap.add_argument("--ray", action="store_true", help="measure Ray actors' throughput too")
    ap.add_argument("--out", help="write the JSON here (default: print it)")
    args = ap.parse_args()
    cases = []
    for n in range(2, args.max_n + 1):
        for learner in ("drrql-msav", "drrql-comm"):
            cases.append(case(learner, n, args.episodes, args.cycles, "processes"))
            print(json.dumps(cases[-1]), flush=True)
    backends = ["processes", "ray"] if args.ray else ["processes"]
    try:
        speed = throughput("drrql-msav", args.throughput_episodes, args.cycles, backends)
        # drrql-plus: its robots also sweep their models on their own turns
        plus = throughput("drrql-plus", args.plus_episodes, args.cycles, backends)
    finally:
        if args.ray:
            import ray

            ray.shutdown()
    print(json.dumps(speed), json.dumps(plus), flush=True)
    report = {
        "machine": f"{platform.system()} {platform.machine()} ({os.cpu_count()} cores)",
        "python": platform.python_version(),
        "episodes": args.episodes,
        "max_cycles": args.cycles,
        "transport": ping_pong(),
        "throughput": speed,
        "throughput_drrql_plus": plus,
        "cases": cases,
    }
    text = json.dumps(report, indent=2) + "\n"
    if args.out:
        from drrql.atomic import atomic_write

        atomic_write(args.out, text)
    else:
        print(text)


if __name__ == "__main__":
    main()

"""The distributed learner: one process per robot (docs/distributed.md).

Equivalence with the inline run (tables, vetoes, evaluations, tip cells byte for byte), the
messages counted, the gate's rejections, the agreement, failure detection and restart.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drrql.config import RunConfig
from drrql.distributed import RobotFailedError, Team, train_distributed
from drrql.distributed.messages import Gate, Msg, baton_of, state_of
from drrql.errors import ConfigError, TrainingStoppedError
from drrql.protocol import train
from drrql.results import write_run

RUN_FILES = ("tables.npz", "evaluations.csv", "tip_cells.csv")


def small(learner: str, **fields: Any) -> RunConfig:
    """A short run: a few hundred local moves per batch, evaluations every 10 episodes."""
    over = {"learner": learner, "episodes": 30, "eval_every": 10, "eval_start": 10}
    over.update({"max_cycles": 40, **fields})
    return RunConfig.from_overrides(over)


def inline_files(config: RunConfig, seed: int, out: Path) -> dict[str, bytes]:
    write_run(out, train(config, seed), 0.0)
    return {name: (out / name).read_bytes() for name in RUN_FILES}


def team_files(result: Any, extra: dict[str, Any], out: Path) -> dict[str, bytes]:
    write_run(out, result, 0.0, extra=extra)
    return {name: (out / name).read_bytes() for name in RUN_FILES}


# --------------------------------------------------------------------------- units


def test_gate_rejects_duplicate_late_and_out_of_turn() -> None:
    gate = Gate()
    obs = Msg("observation", "env", 3, 0, 5, 1, None)
    assert gate.offer(obs, "env")
    assert not gate.offer(obs._replace(seq=2), "env")  # the same step again
    assert gate.take("observation", 3, 0, 5, "env") == obs
    assert not gate.offer(Msg("observation", "env", 3, 0, 4, 3, None), "env")  # passed already
    assert not gate.offer(Msg("turn", "R3", 3, 0, 6, 1, None), "R2")  # R2's to send
    assert not gate.offer(Msg("observation", "env", 2, 9, 9, 4, None), "env")  # an older job
    assert gate.rejected == {"duplicate": 1, "late": 2, "out_of_turn": 1}
    assert gate.offer(Msg("observation", "env", 3, 0, 6, 5, None), "env")  # the next step


def test_baton_carries_the_stream_exactly() -> None:
    rng = np.random.default_rng(7)
    rng.random(3)
    copy = np.random.Generator(np.random.PCG64())
    copy.bit_generator.state = state_of(baton_of(rng.bit_generator.state))
    assert copy.random() == rng.random()


class LossyRobot:
    """A robot for the agreement alone: its messages go through a network that loses some."""

    def __init__(self, name: str, net: list[tuple[str, Msg]], rng: np.random.Generator) -> None:
        self.name, self.order, self.net, self.rng = name, [], net, rng
        self.ep = self
        self.seq = 0
        self.request = 0

    def reply(self, op: str, data: Any = None, request: int | None = None) -> None:
        """The coordinator is not part of this test."""

    def make(self, kind: str, job: int, episode: int, step: int, body: Any) -> Msg:
        self.seq += 1
        return Msg(kind, self.name, job, episode, step, self.seq, body)

    def send(self, dst: str, msg: Msg) -> None:
        if self.rng.random() > 0.4:  # 40 % of the messages are lost
            self.net.append((dst, msg))
            if self.rng.random() < 0.2:  # and some arrive twice
                self.net.append((dst, msg))


def test_agreement_survives_message_loss_and_duplicates() -> None:
    from drrql.distributed.agreement import Agreement

    net: list[tuple[str, Msg]] = []
    rng = np.random.default_rng(0)
    robots = {f"R{k}": LossyRobot(f"R{k}", net, rng) for k in (3, 1, 10, 2)}
    sides = {name: Agreement(robot) for name, robot in robots.items()}
    members = [(name, 1 if name == "R2" else 0) for name in robots]  # R2 was replaced once
    for side in sides.values():
        side.start(4, members)
    for _ in range(200):
        while net:
            dst, msg = net.pop(0)
            if dst in sides:
                sides[dst].receive(msg)
        if all(side.committed for side in sides.values()):
            break
        for side in sides.values():
            side.retry()
    assert {robot.name: robot.order for robot in robots.values()} == {
        name: ["R1", "R2", "R3", "R10"] for name in robots
    }
    assert all(side.committed and side.committed[0] == 4 for side in sides.values())


def test_centralized_is_refused() -> None:
    with pytest.raises(ConfigError, match="one table for all robots"):
        Team(small("centralized"))


# --------------------------------------------------------------------------- equivalence


@pytest.fixture(scope="module")
def msav_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """drrql-msav with slip and traces: inline and processes."""
    config = small("drrql-msav", slip=0.1, lam=0.5, max_traces=20)
    root = tmp_path_factory.mktemp("msav")
    want = inline_files(config, 5, root / "inline")
    result, extra = train_distributed(config, 5, agents="processes")
    return {"want": want, "got": team_files(result, extra, root / "team"), "extra": extra,
            "result": result, "config": config}  # fmt: skip


def test_processes_equal_inline_msav(msav_run: dict[str, Any]) -> None:
    for name in RUN_FILES:
        assert msav_run["got"][name] == msav_run["want"][name], name


def test_robots_hold_only_their_own_tables(msav_run: dict[str, Any]) -> None:
    assert msav_run["result"].learner.foreign_rows() == 0


def test_manifest_counts_messages_per_local_move(msav_run: dict[str, Any]) -> None:
    extra = msav_run["extra"]
    assert extra["agreed_order"] == ["R1", "R2", "R3", "R4"]
    training = extra["messages"]["training"]
    moves = training["local_moves"]
    assert moves == msav_run["result"].local_moves
    assert training["messages"]["action"] == moves
    assert training["messages"]["observation"] == 4 * moves  # one broadcast to 4 robots
    assert "value" not in training["messages"]  # communication-free: no value messages
    # one hand-over per move but the episode's last, plus one per job from the coordinator
    assert moves - training["episodes"] <= training["messages"]["turn"] <= moves + 3
    composed = extra["messages"]["composed_evaluation"]
    assert composed["compose_messages_per_joint_action"] == 3.0  # N − 1
    assert composed["bytes_per_episode"] > 0


@pytest.mark.slow  # two team runs: about 10 s
def test_a_resumed_run_counts_the_messages_of_the_whole_run(
    msav_run: dict[str, Any], tmp_path: Path
) -> None:
    """Stopped after its first checkpoint and resumed in new processes, the run's ``messages``
    are the uninterrupted run's: the checkpoint keeps the committed jobs' statistics."""
    config, checkpoint, calls = msav_run["config"], tmp_path / "run.checkpoint.npz", [0]

    def stop_soon() -> bool:
        calls[0] += 1
        return calls[0] > 2

    with pytest.raises(TrainingStoppedError):
        train_distributed(
            config, 5, checkpoint=checkpoint, checkpoint_every=10, should_stop=stop_soon
        )
    result, extra = train_distributed(config, 5, checkpoint=checkpoint, checkpoint_every=10)
    got, want = extra["messages"], msav_run["extra"]["messages"]
    assert sorted(got) == sorted(want)
    for kind in ("training", "round_robin_evaluation", "composed_evaluation"):
        for field in ("messages", "episodes", "local_moves", "joint_actions"):
            assert got[kind].get(field) == want[kind].get(field), (kind, field)
        for name, size in want[kind]["bytes"].items():  # sequence numbers pickle to other sizes
            assert got[kind]["bytes"][name] == pytest.approx(size, rel=0.02), (kind, name)
    assert team_files(result, extra, tmp_path / "resumed") == msav_run["want"]


@pytest.mark.parametrize(
    ("learner", "fields"),
    [
        ("drrql", {}),
        ("drrql-comm", {"slip": 0.2, "exploration": "epsilon", "tie_break": "random"}),
    ],
)
@pytest.mark.slow
def test_processes_equal_inline(tmp_path: Path, learner: str, fields: dict[str, Any]) -> None:
    config = small(learner, **fields)
    want = inline_files(config, 2, tmp_path / "inline")
    result, extra = train_distributed(config, 2, agents="processes")
    assert team_files(result, extra, tmp_path / "team") == want
    if learner == "drrql-comm":
        training = extra["messages"]["training"]
        assert 0 < training["value_messages_per_local_move"] < 1.0  # none after a terminal move


def plus_config(**fields: Any) -> RunConfig:
    """drrql-plus on a goal one cell off the tip's start: under slip 0.1 its robots see the goal
    (episode 73 on seed 3), then imagine rows and plan from them, within 80 episodes."""
    return small("drrql-plus", **{"slip": 0.1, "goal": [0, 1], "episodes": 80, **fields})


def test_processes_equal_inline_plus(tmp_path: Path) -> None:
    config = plus_config()
    want = inline_files(config, 3, tmp_path / "inline")
    result, extra = train_distributed(config, 3, agents="processes")
    assert team_files(result, extra, tmp_path / "team") == want
    assert result.learner.foreign_rows() == 0
    assert result.first_train_goal >= 0  # the goal and the imagined rows were covered
    assert extra["messages"]["training"]["messages"]["observation"] == 4 * result.local_moves


@pytest.mark.slow
def test_authors_code_preset_equal_inline(tmp_path: Path) -> None:
    config = RunConfig.from_overrides(
        {"learner": "drrql", "episodes": 30, "eval_every": 10, "eval_start": 10, "max_cycles": 40},
        preset="authors-code",
    )
    want = inline_files(config, 1, tmp_path / "inline")
    result, extra = train_distributed(config, 1, agents="processes")
    assert team_files(result, extra, tmp_path / "team") == want


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["drrql-msav", "drrql-plus"])
def test_ray_equal_inline(tmp_path: Path, learner: str) -> None:
    """Ray actors (a local instance, 2 CPUs): about a minute on 2 cores."""
    ray = pytest.importorskip("ray")
    if learner == "drrql-plus":
        config = plus_config(episodes=25)
    else:
        config = small("drrql-msav", episodes=20, max_cycles=30)
    want = inline_files(config, 4, tmp_path / "inline")
    try:
        result, extra = train_distributed(config, 4, agents="ray")
        assert not ray.is_initialized()  # the team shut down the Ray it started
    finally:
        ray.shutdown()
    assert team_files(result, extra, tmp_path / "team") == want
    assert extra["agents"] == "ray"


# --------------------------------------------------------------------------- faults


def killer(robot: str, at_job: int, sig: int, delay: float = 0.15) -> tuple[Any, dict[str, float]]:
    """An ``on_job`` hook that sends ``sig`` to ``robot`` ``delay`` s into the ``at_job``-th
    job (1-based: training batches and evaluation episodes in the protocol's order)."""
    when: dict[str, float] = {"jobs": 0}

    def hook(team: Team, job: int) -> None:
        when["jobs"] += 1
        if when["jobs"] != at_job:
            return

        def fire() -> None:
            time.sleep(delay)
            when["t"] = time.monotonic()
            os.kill(team.pids[robot], sig)

        threading.Thread(target=fire, daemon=True).start()

    return hook, when


@pytest.fixture
def backend(request: pytest.FixtureRequest) -> Any:
    """The team backend of a parametrized test; Ray's local instance is shut down after it."""
    if request.param == "ray":
        ray = pytest.importorskip("ray")
        yield "ray"
        ray.shutdown()
    else:
        yield request.param


#: Both team backends; Ray's start-up makes its runs slow (about a minute each on 2 cores).
BACKENDS = ["processes", pytest.param("ray", marks=pytest.mark.slow)]


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS, indirect=True)
def test_killed_robot_stops_the_run_and_keeps_the_checkpoint(tmp_path: Path, backend: str) -> None:
    config = small("drrql-msav", episodes=40)
    checkpoint = tmp_path / "run.checkpoint.npz"
    hook, when = killer("R2", at_job=8, sig=signal.SIGKILL)
    with pytest.raises(RobotFailedError, match="R2") as info:
        train_distributed(
            config, 3, agents=backend, timeout=1.0, on_job=hook, checkpoint=checkpoint,
            checkpoint_every=10,
        )  # fmt: skip
    detected = info.value.detected_at - when["t"]
    assert detected < 1.0 + 0.5  # the bound: timeout + poll, with slack for a loaded machine
    assert info.value.robot == "R2"
    assert checkpoint.exists()  # the last checkpoint stays; the same call resumes from it
    want = inline_files(config, 3, tmp_path / "inline")
    result, extra = train_distributed(
        config, 3, agents=backend, checkpoint=checkpoint, checkpoint_every=10
    )
    assert team_files(result, extra, tmp_path / "resumed") == want


@pytest.mark.parametrize("backend", BACKENDS, indirect=True)
def test_killed_robot_is_restarted_and_the_run_ends_as_uninterrupted(
    tmp_path: Path, backend: str
) -> None:
    config = small("drrql-msav", slip=0.1)
    want = inline_files(config, 6, tmp_path / "inline")
    hook, when = killer("R3", at_job=4, sig=signal.SIGKILL)
    # a SIGKILL is seen by the exit code at once; a long heartbeat timeout keeps a loaded
    # machine's stalls from passing for a second loss
    result, extra = train_distributed(
        config, 6, agents=backend, restart=True, timeout=10.0, on_job=hook
    )
    assert when.get("t")
    assert team_files(result, extra, tmp_path / "team") == want
    restarts = extra["messages"]["faults"]["restarts"]
    assert [r["robot"] for r in restarts] == ["R3"]
    # the order was agreed again with the replaced robot's new incarnation
    rounds = extra["agreement"]["rounds"]
    assert len(rounds) == 2 and rounds[1]["order"] == ["R1", "R2", "R3", "R4"]
    assert ["R3", 1] in rounds[1]["members"] and ["R3", 0] in rounds[0]["members"]


def test_a_robot_lost_just_after_a_commit_does_not_train_the_batch_twice(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A training batch is committed (every member's state saved as the next version) and its
    messages counted before; a loss found after the commit rolls back to the state after the
    batch, so nothing may follow the commit that could find one (it did, and the batch was
    trained again from its own end)."""
    config = small("drrql-msav")
    want = inline_files(config, 3, tmp_path / "inline")
    commit = Team._snapshot
    killed: list[int] = []

    def commit_then_kill(team: Team) -> None:
        commit(team)
        if not killed:
            killed.append(team.pids["R2"])
            os.kill(team.pids["R2"], signal.SIGKILL)
            time.sleep(0.3)  # dead before the team's next message

    monkeypatch.setattr(Team, "_snapshot", commit_then_kill)
    result, extra = train_distributed(config, 3, restart=True, timeout=10.0)
    assert killed
    assert team_files(result, extra, tmp_path / "team") == want
    assert [r["robot"] for r in extra["messages"]["faults"]["restarts"]] == ["R2"]


@pytest.mark.slow
def test_killed_plus_robot_is_restarted_and_the_run_ends_as_uninterrupted(tmp_path: Path) -> None:
    """drrql-plus's restart: the replacement loads its own checkpoint (its model, sweeps' queue
    and vetoes), the others roll back, and the run ends as the inline run."""
    config = plus_config()
    want = inline_files(config, 3, tmp_path / "inline")
    hook, when = killer("R2", at_job=3, sig=signal.SIGKILL)
    result, extra = train_distributed(config, 3, restart=True, timeout=10.0, on_job=hook)
    assert when.get("t")
    assert team_files(result, extra, tmp_path / "team") == want
    assert [r["robot"] for r in extra["messages"]["faults"]["restarts"]] == ["R2"]


@pytest.mark.slow
def test_stopped_robot_is_treated_as_dead(tmp_path: Path) -> None:
    config = small("drrql")
    want = inline_files(config, 8, tmp_path / "inline")
    hook, when = killer("R1", at_job=2, sig=signal.SIGSTOP)
    result, extra = train_distributed(config, 8, restart=True, timeout=1.0, on_job=hook)
    restarts = extra["messages"]["faults"]["restarts"]
    assert restarts[0]["robot"] == "R1" and restarts[0]["reason"] == "no heartbeat"
    assert 1.0 <= restarts[0]["silent_seconds"] < 1.0 + 0.5
    assert team_files(result, extra, tmp_path / "team") == want


@pytest.mark.slow
def test_duplicate_late_and_out_of_turn_messages_are_rejected(tmp_path: Path) -> None:
    config = small("drrql-msav", episodes=20)
    want = inline_files(config, 9, tmp_path / "inline")
    plan = {"every": 7, "duplicate": True, "out_of_turn": True, "late": True}
    result, extra = train_distributed(config, 9, faults={"R2": plan})
    assert team_files(result, extra, tmp_path / "team") == want
    rejected = extra["messages"]["faults"]["rejected"]
    assert rejected["duplicate"] > 0 and rejected["out_of_turn"] > 0 and rejected["late"] > 0


# --------------------------------------------------------------------------- command line


def test_deploy_composes_by_messages_and_matches_the_last_evaluation(tmp_path: Path) -> None:
    from drrql.cli import main
    from drrql.results import read_evaluations

    config = small("drrql-msav", episodes=20)
    write_run(tmp_path / "run", train(config, 2), 0.0)
    assert main(["deploy", str(tmp_path / "run"), "--out", str(tmp_path / "demo")]) == 0
    summary = json.loads((tmp_path / "demo" / "deploy.json").read_text())
    last = [e for e in read_evaluations(tmp_path / "run") if e["policy"] == "composed"][-1]
    assert (summary["outcome"], summary["joint_steps"]) == (last["outcome"], last["length"])
    assert summary["compose_per_joint_action"] == 3.0
    rows = (tmp_path / "demo" / "messages.csv").read_text().splitlines()
    assert rows[0] == "time_s,src,dst,kind,episode,step,bytes"
    assert sum(",compose," in r for r in rows) == 3 * summary["joint_steps"]
    assert (tmp_path / "demo" / "episode.gif").read_bytes()[:6] == b"GIF89a"
    (tmp_path / "a-file").write_text("")
    for bad, named in (
        (["--out", str(tmp_path / "run")], "is RUN_DIR itself"),
        (["--out", str(tmp_path / "a-file")], "exists and is not a folder"),
        (["--out", str(tmp_path / "other"), "--seed", "-1"], "--seed"),
    ):
        assert main(["deploy", str(tmp_path / "run"), *bad]) == 2, named
    assert not (tmp_path / "other").exists()


@pytest.mark.slow
def test_train_command_with_processes_and_restart(tmp_path: Path) -> None:
    from drrql.cli import main

    base = ["train", "--learner", "drrql", "--episodes", "20", "--no-progress", "--seed", "1"]
    fields = ["eval_every=10", "eval_start=10", "max_cycles=40"]
    assert main([*base, "--out", str(tmp_path / "inline"), *fields]) == 0
    team = ["--agents", "processes", "--restart", "--out", str(tmp_path / "team")]
    assert main([*base, *team, *fields]) == 0
    for name in RUN_FILES:
        assert (tmp_path / "team" / name).read_bytes() == (tmp_path / "inline" / name).read_bytes()
    manifest = json.loads((tmp_path / "team" / "manifest.json").read_text())
    assert manifest["agents"] == "processes" and manifest["agreed_order"] == [
        "R1",
        "R2",
        "R3",
        "R4",
    ]
    assert not list(tmp_path.glob(".team.*"))  # checkpoint and robots' files removed
    assert main([*base, "--learner", "centralized", "--agents", "processes", "--out",
                 str(tmp_path / "c"), *fields]) == 2  # fmt: skip

"""A loadable policy: ``drrql.load_policy`` replays a run's greedy evaluation in the PettingZoo
environments, from every observation form, and ``drrql render --policy`` draws it."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import drrql
from drrql import protocol
from drrql.cli import main
from drrql.config import RunConfig
from drrql.envs import hose_v0
from drrql.policy import PolicyError, load_policy
from drrql.results import RunIntegrityError, read_evaluations, write_run

TINY = {
    "half_width": 3,
    "start": [[1, 0], [2, 0]],
    "goal": [-2, 1],
    "max_segment": 2.5,
    "max_cycles": 30,
    "eval_every": 300,
    "eval_start": 300,
}


def trained(tmp_path_factory, learner: str, episodes: int = 900, **fields):
    config = RunConfig.from_overrides({**TINY, **fields, "learner": learner, "episodes": episodes})
    result = protocol.train(config, 0, progress=False)
    out = tmp_path_factory.mktemp(learner) / "run"
    write_run(out, result, 1.0)
    return out


@pytest.fixture(scope="module")
def msav(tmp_path_factory):
    return trained(tmp_path_factory, "drrql-msav")


@pytest.mark.parametrize(
    "learner",
    [
        "drrql-msav", "drrql", "centralized", "drrql-plus", "team-ql", "distributed-ql",
        "hysteretic-ql",
    ],
)  # fmt: skip
def test_a_rollout_repeats_the_runs_last_greedy_evaluation(tmp_path_factory, learner):
    run = trained(tmp_path_factory, learner)
    policy = drrql.load_policy(run)
    name = "round_robin" if policy.game == "round_robin" else "joint"
    last = [e for e in read_evaluations(run) if e["policy"] == name][-1]
    rollout = policy.rollout(max_cycles=policy.config.learner.eval_cycles)
    assert (rollout.outcome, rollout.length) == (last["outcome"], last["length"])
    assert rollout.ret == pytest.approx(last["return"], abs=1e-12)
    assert len(rollout.positions) == rollout.length + 1


def test_the_tiny_task_is_solved_and_the_rollout_ends_at_the_goal(msav):
    policy = load_policy(msav)
    rollout = policy.rollout()
    assert rollout.outcome == "goal" and rollout.rewards[-1] == 10.0
    assert tuple(rollout.positions[-1][-1]) == tuple(policy.task.goal)


@pytest.mark.parametrize("observation", ["dict", "box", "masked"])
def test_act_reads_every_observation_form_alike(msav, observation):
    policy = load_policy(msav)
    env = hose_v0.env(task=policy.task, observation=observation)
    env.reset()
    reference = policy.rollout()
    for t, agent in enumerate(env.agent_iter()):
        obs, _, terminated, truncated, _ = env.last()
        if terminated or truncated:
            env.step(None)
            continue
        action = policy.act(obs, agent)
        assert action == reference.actions[t]
        assert policy.act(obs, policy.robot_index(agent)) == action
        env.step(np.array(action))  # a 0-d array, as vectorized clients hand back


def test_the_wrong_env_or_agent_is_refused_by_name(msav):
    policy = load_policy(msav)
    with pytest.raises(PolicyError, match="parallel_env|hose_v0.env"):
        policy.rollout(hose_v0.parallel_env(task=policy.task))
    with pytest.raises(PolicyError, match="goal"):
        policy.rollout(hose_v0.env(task=policy.task.replace(goal=(-1, 2))))
    with pytest.raises(PolicyError, match="agent"):
        policy.act({"offsets": np.zeros((2, 2))}, "robot_9")
    with pytest.raises(PolicyError, match="3 offset values, expected 4"):
        policy.act(np.zeros(3, dtype=np.float32), "robot_1")


def test_a_damaged_or_unloadable_run_is_refused(msav, tmp_path, tmp_path_factory):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(msav, copy)
    (copy / "tables.npz").write_bytes(b"junk")
    with pytest.raises(RunIntegrityError, match="tables.npz"):
        load_policy(copy)
    with pytest.raises(PolicyError, match="no manifest.json"):
        load_policy(tmp_path)
    crl = trained(tmp_path_factory, "coordinated-rl", episodes=300)
    with pytest.raises(PolicyError, match="coordinated-rl"):
        load_policy(crl)


def test_render_policy_draws_the_greedy_episode(msav, tmp_path, capsys):
    out = tmp_path / "ep.gif"
    assert main(["render", "--policy", str(msav), "--out", str(out)]) == 0
    line = capsys.readouterr().out
    rollout = load_policy(msav).rollout()
    assert f"{rollout.length} move(s)" in line and "goal" in line
    with Image.open(out) as gif:
        assert gif.n_frames == rollout.length + 1
    png = tmp_path / "last.png"
    assert main(["render", "--policy", str(msav), "--out", str(png)]) == 0
    assert png.stat().st_size > 0


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--set", "slip=0.1"], "--set: not with --policy"),
        (["--mode", "joint"], "--mode: not with --policy"),
        (["--actions", "0;1"], "not allowed with argument --policy"),
    ],
)
def test_render_policy_refuses_options_that_change_the_task(msav, tmp_path, capsys, extra, needle):
    code = main(["render", "--policy", str(msav), "--out", str(tmp_path / "a.gif"), *extra])
    assert code == 2 and needle in capsys.readouterr().err
    assert not (tmp_path / "a.gif").exists()

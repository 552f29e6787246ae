"""Tests of the PettingZoo environments (drrql.env): conformance, determinism, parity with HoseTask."""

from __future__ import annotations

import types

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.seeding import np_random
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    seed_test,
)

from drrql import OUTCOME_NAMES, ConfigError, HoseTask
from drrql.env import HoseAECEnv, HoseParallelEnv, env, parallel_env

NONE = 4

#: One robot on the paper's 19×19 grid with a long hose and a far goal: no sequence of fewer
#: than 8 random moves can violate a rule or reach the goal (|x|, |y| ≤ 1 + moves < 9, no other
#: robot to collide with, a single segment cannot cross itself, the goal is 17 moves away).
SAFE_FIELDS = {"start": [(0, 1)], "goal": (9, 9), "max_segment": 20.0}

#: The tip one step below the goal: robot_2 moving up wins, robot_1 moving up collides.
GOAL_MAP = """
..G..
..2..
..1..
..S..
.....
"""

# PettingZoo's checkers warn about style (a Dict observation is "not a NumPy array"); not errors.
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _safe(constructor, **fields):
    return constructor(**{**SAFE_FIELDS, **fields})


def _source(task: HoseTask) -> np.ndarray:
    return np.array(task.source, dtype=np.int64)


def _check_observation(e, agent: str, obs: dict, on_grid: bool) -> None:
    """The observation agrees with the positions and with HoseTask's own flags."""
    task, pos = e.task, e.positions
    robot = e.possible_agents.index(agent)
    assert e.observation_space(agent).contains(obs)
    np.testing.assert_array_equal(_source(task) + np.cumsum(obs["offsets"], axis=0), pos)
    np.testing.assert_array_equal(obs["cell"], pos[robot])
    if on_grid:  # HoseTask refuses off-grid positions; the env still observes them
        assert tuple(bool(f) for f in obs["flags"]) == task.obstacle_flags(pos, robot)


def _check_info(task: HoseTask, info: dict, result) -> None:
    assert info["outcome"] == result.outcome
    assert info["violations"] == result.violations
    if "overstretch" in result.violations:
        assert info["state"] == -1
    elif all(task.in_grid(c) for c in result.positions):
        assert info["state"] == task.encode(result.positions)


# --------------------------------------------------------------------------- PettingZoo's tests


@pytest.mark.parametrize(
    "make",
    [
        lambda: env(),
        lambda: env(slip=0.2),
        lambda: _safe(env, max_cycles=6),  # reaches truncation
        lambda: _safe(env, max_cycles=6, slip=0.5),
    ],
)
def test_api(make) -> None:
    api_test(make(), num_cycles=200)


@pytest.mark.parametrize(
    "make",
    [
        lambda: parallel_env(),
        lambda: parallel_env(slip=0.2),
        lambda: _safe(parallel_env, slip=0.5),  # parallel_api_test sets max_cycles itself
    ],
)
def test_parallel_api(make) -> None:
    parallel_api_test(make(), num_cycles=200)


def test_seed() -> None:
    seed_test(env)
    seed_test(lambda: env(slip=0.2))
    seed_test(lambda: _safe(env, slip=0.2, max_cycles=60), num_cycles=100)
    parallel_seed_test(parallel_env)
    parallel_seed_test(lambda: parallel_env(slip=0.2))
    parallel_seed_test(lambda: _safe(parallel_env, slip=0.2))


def test_max_cycles() -> None:
    mod = types.SimpleNamespace(
        env=lambda **kw: _safe(env, **kw), parallel_env=lambda **kw: _safe(parallel_env, **kw)
    )
    max_cycles_test(mod)


# --------------------------------------------------------------------------- truncation


@pytest.mark.parametrize("max_cycles", [3, 400])
def test_aec_truncation_on_the_paper_task(max_cycles: int) -> None:
    e = env(max_cycles=max_cycles)
    e.reset(seed=0)
    n = len(e.possible_agents)
    moves = 0
    while not any(e.truncations.values()):
        assert not any(e.terminations.values())
        e.step(NONE)
        moves += 1
        assert e.infos[e.agent_selection]["outcome"] == "ok"
    assert moves == max_cycles * n
    assert all(e.truncations.values()) and not any(e.terminations.values())
    np.testing.assert_array_equal(e.positions, e.task.start_positions)
    # the dead steps: every robot once, with None, in any order
    seen = []
    for agent in e.agent_iter():
        _, reward, terminated, truncated, _ = e.last()
        assert truncated and not terminated and reward == 0.0
        seen.append(agent)
        e.step(None)
    assert sorted(seen) == sorted(e.possible_agents)
    assert e.agents == []
    with pytest.raises(RuntimeError):
        e.step(NONE)


@pytest.mark.parametrize("max_cycles", [3, 400])
def test_parallel_truncation_on_the_paper_task(max_cycles: int) -> None:
    e = parallel_env(max_cycles=max_cycles)
    e.reset(seed=0)
    steps = 0
    while e.agents:
        _, rewards, terminations, truncations, infos = e.step(dict.fromkeys(e.agents, NONE))
        steps += 1
        assert not any(terminations.values())
        assert set(rewards) == set(e.possible_agents) and set(rewards.values()) == {0.0}
    assert steps == max_cycles
    assert all(truncations.values())
    assert {i["outcome"] for i in infos.values()} == {"ok"}
    with pytest.raises(RuntimeError):
        e.step({})


def test_max_cycles_can_be_set() -> None:
    e = parallel_env()
    e.max_cycles = 2
    assert e.task.max_cycles == 2 and e.max_cycles == 2
    e.reset()
    e.step({})
    _, _, _, truncations, _ = e.step({})
    assert all(truncations.values()) and e.agents == []
    with pytest.raises(ConfigError, match="max_cycles"):
        e.max_cycles = 0


# --------------------------------------------------------------------------- determinism


def _aec_run(e: HoseAECEnv, seed: int, script: list[int]) -> tuple[list, list[int], int]:
    """Play ``script`` (one action per live local move), resetting whenever an episode ends.

    Returns everything seen, the executed actions and the number of resets."""
    trace, executed = [], []
    resets = 0
    e.reset(seed=seed)
    for action in script:
        agent = e.agent_selection
        e.step(action)
        executed.append(e.infos[agent]["executed_action"])
        trace.append((agent, e.observe(agent), dict(e.rewards), dict(e._cumulative_rewards)))
        trace.append((dict(e.terminations), dict(e.truncations), dict(e.infos), e.positions))
        if all(e.terminations.values()) or all(e.truncations.values()):
            for _ in e.agent_iter():
                trace.append(e.last())
                e.step(None)
            e.reset()
            resets += 1
    return trace, executed, resets


def _parallel_run(
    e: HoseParallelEnv, seed: int, script: list[list[int]]
) -> tuple[list, list[int], int]:
    trace, executed = [], []
    resets = 0
    trace.append(e.reset(seed=seed))
    for joint in script:
        step = e.step(dict(zip(e.agents, joint, strict=True)))
        trace.append((step, e.positions))
        executed.extend(info["executed_action"] for info in step[4].values())
        if not e.agents:
            trace.append(e.reset())
            resets += 1
    return trace, executed, resets


def test_aec_multi_step_determinism() -> None:
    rng = np.random.default_rng(7)
    # mostly `none`, so that episodes last a while on the paper's task
    script = [int(a) for a in np.where(rng.random(400) < 0.6, NONE, rng.integers(0, 5, 400))]
    trace1, executed1, resets = _aec_run(env(slip=0.3, max_cycles=15), 11, script)
    trace2, executed2, _ = _aec_run(env(slip=0.3, max_cycles=15), 11, script)
    assert resets >= 3
    assert executed1 == executed2 and executed1 != script
    for a, b in zip(trace1, trace2, strict=True):
        assert data_equivalence(a, b)
    _, executed3, _ = _aec_run(env(slip=0.3, max_cycles=15), 12, script)
    assert executed1 != executed3


def test_parallel_multi_step_determinism() -> None:
    rng = np.random.default_rng(8)
    acts = np.where(rng.random((300, 4)) < 0.8, NONE, rng.integers(0, 5, (300, 4)))
    script = [[int(a) for a in row] for row in acts]
    trace1, executed1, resets = _parallel_run(parallel_env(slip=0.3, max_cycles=10), 21, script)
    trace2, executed2, _ = _parallel_run(parallel_env(slip=0.3, max_cycles=10), 21, script)
    assert resets >= 3
    assert executed1 == executed2
    for a, b in zip(trace1, trace2, strict=True):
        assert data_equivalence(a, b)
    _, executed3, _ = _parallel_run(parallel_env(slip=0.3, max_cycles=10), 22, script)
    assert executed1 != executed3


@pytest.mark.parametrize("slip", [1.0, 0.4])
def test_slip_draws_like_the_kernel(slip: float) -> None:
    """Executed actions follow `rng.random() < slip`, then `rng.integers(0, 5)`, from np_random."""
    seed = 5
    chosen = [0, 1, 2, 3, 4] * 8
    ref, _ = np_random(seed)
    expected = [int(ref.integers(0, 5)) if ref.random() < slip else a for a in chosen]
    task = HoseTask(slip=slip, **SAFE_FIELDS)

    e = env(task=task)
    e.reset(seed=seed)
    got = []
    for a in chosen:
        if any(e.terminations.values()):
            break
        e.step(a)
        got.append(e.infos["robot_1"]["executed_action"])
    assert got == expected[: len(got)] and len(got) >= 5

    p = parallel_env(task=task)
    p.reset(seed=seed)
    got = []
    for a in chosen:
        if not p.agents:
            break
        got.append(p.step({"robot_1": a})[4]["robot_1"]["executed_action"])
    assert got == expected[: len(got)] and len(got) >= 5


def test_no_draws_without_slip() -> None:
    e = env()
    e.reset(seed=3)
    before = e.np_random.bit_generator.state
    for _ in range(3):
        e.step(NONE)
    assert e.np_random.bit_generator.state == before
    p = parallel_env()
    p.reset(seed=3)
    before = p.np_random.bit_generator.state
    p.step({"robot_1": 1})
    assert p.np_random.bit_generator.state == before


# --------------------------------------------------------------------------- parity with HoseTask


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_parallel_agrees_with_task_move(slip: float) -> None:
    rng = np.random.default_rng(1)
    e = parallel_env(slip=slip)
    task = e.task
    obs, infos = e.reset(seed=1)
    outcomes = set()
    for _ in range(300):
        before = e.positions
        joint = np.where(rng.random(4) < 0.7, NONE, rng.integers(0, 5, 4))
        obs, rewards, terminations, truncations, infos = e.step(
            {a: int(x) for a, x in zip(e.agents, joint, strict=True)}
        )
        executed = [infos[a]["executed_action"] for a in e.possible_agents]
        if slip == 0.0:
            assert executed == joint.tolist()
        result = task.move(before, executed)
        np.testing.assert_array_equal(e.positions, result.positions)
        on_grid = all(task.in_grid(c) for c in result.positions)
        for agent in e.possible_agents:
            assert rewards[agent] == result.reward
            assert terminations[agent] == result.terminal
            _check_info(task, infos[agent], result)
            _check_observation(e, agent, obs[agent], on_grid)
        assert e.state_space.contains(e.state())
        np.testing.assert_array_equal(e.state(), result.positions.reshape(-1))
        outcomes.add(result.outcome)
        if not e.agents:
            obs, infos = e.reset()
            np.testing.assert_array_equal(e.positions, task.start_positions)
    assert {"ok", "collision"} <= outcomes


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_aec_agrees_with_task_local_move(slip: float) -> None:
    rng = np.random.default_rng(2)
    e = env(slip=slip)
    task = e.task
    e.reset(seed=2)
    outcomes = set()
    for _ in range(300):
        agent = e.agent_selection
        robot = e.possible_agents.index(agent)
        before = e.positions
        action = NONE if rng.random() < 0.5 else int(rng.integers(0, 5))
        e.step(action)
        executed = e.infos[agent]["executed_action"]
        if slip == 0.0:
            assert executed == action
        result = task.local_move(before, robot, executed)
        np.testing.assert_array_equal(e.positions, result.positions)
        on_grid = all(task.in_grid(c) for c in result.positions)
        for other in e.agents:
            assert e.rewards[other] == result.reward
            assert e.terminations[other] == result.terminal
            assert e.infos[other]["mover"] == agent
            assert e.infos[other]["executed_action"] == (executed if other == agent else NONE)
            _check_info(task, e.infos[other], result)
            _check_observation(e, other, e.observe(other), on_grid)
        outcomes.add(result.outcome)
        if result.terminal:
            for _ in e.agent_iter():
                e.step(None)
            e.reset()
    assert {"ok", "collision"} <= outcomes and outcomes <= set(OUTCOME_NAMES)


def test_observation_after_reset() -> None:
    e = env()
    e.reset()
    for agent in e.agents:
        _check_observation(e, agent, e.observe(agent), on_grid=True)
        assert e.infos[agent] == {
            "outcome": "ok",
            "violations": (),
            "state": e.task.encode(e.task.start),
        }
    obs, infos = parallel_env().reset()
    assert set(obs) == set(infos) == set(e.possible_agents)
    np.testing.assert_array_equal(obs["robot_2"]["offsets"], [[1, 2], [2, -1], [-1, 2], [0, 2]])
    np.testing.assert_array_equal(obs["robot_2"]["cell"], [3, 1])


# --------------------------------------------------------------------------- rewards, terminal states


def test_goal_rewards_everyone() -> None:
    task = HoseTask.from_map(GOAL_MAP)
    e = env(task=task)
    e.reset()
    e.step(NONE)  # robot_1
    e.step(0)  # robot_2 moves up onto the goal
    assert e.rewards == {"robot_1": 10.0, "robot_2": 10.0}
    assert all(e.terminations.values()) and not any(e.truncations.values())
    assert e.infos["robot_1"]["outcome"] == "goal"
    # robot_1's last() sums the rewards since its own turn; robot_2 sees its own move's reward
    seen = []
    for agent in e.agent_iter():
        _, reward, terminated, _, _ = e.last()
        assert reward == 10.0 and terminated
        seen.append(agent)
        e.step(None)
    assert seen == ["robot_1", "robot_2"]

    p = parallel_env(task=task)
    p.reset()
    _, rewards, terminations, _, infos = p.step({"robot_2": 0})
    assert rewards == {"robot_1": 10.0, "robot_2": 10.0} and all(terminations.values())
    assert infos["robot_2"]["outcome"] == "goal" and p.agents == []


def test_violation_rewards_everyone() -> None:
    e = env(task=HoseTask.from_map(GOAL_MAP))
    e.reset()
    e.step(0)  # robot_1 moves up into robot_2
    assert e.rewards == {"robot_1": -1.0, "robot_2": -1.0}
    assert e.infos["robot_2"]["violations"] == ("collision",)
    assert e.agent_selection == "robot_2"
    assert e.last()[1:3] == (-1.0, True)


def test_terminal_states_stay_inside_the_spaces() -> None:
    # the widest offset a violating state can have: two robots stepping apart at the grid's corners
    fields = {"half_width": 2, "start": [(-2, -2), (2, 1)], "goal": (2, -2), "max_segment": 6.0}
    p = parallel_env(**fields)
    p.reset()
    obs, _, terminations, _, infos = p.step({"robot_1": 3, "robot_2": 1})
    assert infos["robot_1"]["violations"] == ("out_of_bounds", "overstretch")
    assert infos["robot_1"]["state"] == -1 and all(terminations.values())
    np.testing.assert_array_equal(obs["robot_2"]["offsets"], [[-3, -2], [6, 3]])
    for agent, o in obs.items():
        assert p.observation_space(agent).contains(o)
    assert p.state_space.contains(p.state())

    e = env(half_width=1, start=[(1, 0)], goal=(-1, 0))
    e.reset()
    e.step(1)
    assert e.infos["robot_1"]["outcome"] == "out_of_bounds"
    assert e.observation_space("robot_1").contains(e.observe("robot_1"))
    assert e.state_space.contains(e.state())


# --------------------------------------------------------------------------- invalid input


@pytest.mark.parametrize("bad", [7, -1, 2.5, "up", None, True, np.array([1]), [0]])
def test_invalid_aec_action_changes_nothing(bad) -> None:
    e = env(slip=0.5)
    e.reset(seed=4)
    e.step(NONE)
    snapshot = (
        e.positions,
        e.agent_selection,
        dict(e.rewards),
        dict(e._cumulative_rewards),
        dict(e.infos),
        e.np_random.bit_generator.state,
    )
    with pytest.raises(ValueError):
        e.step(bad)
    after = (
        e.positions,
        e.agent_selection,
        dict(e.rewards),
        dict(e._cumulative_rewards),
        dict(e.infos),
        e.np_random.bit_generator.state,
    )
    assert data_equivalence(snapshot, after)


@pytest.mark.parametrize(
    "bad",
    [
        {"robot_1": 7},
        {"robot_1": 0, "robot_2": -1},
        {"robot_1": 2.5},
        {"robot_3": None},
        {"robot_9": 0},
        [0, 0, 0, 0],
    ],
)
def test_invalid_parallel_action_changes_nothing(bad) -> None:
    p = parallel_env(slip=0.5)
    p.reset(seed=4)
    before = (p.positions, p.np_random.bit_generator.state, list(p.agents))
    with pytest.raises(ValueError):
        p.step(bad)
    assert data_equivalence(before, (p.positions, p.np_random.bit_generator.state, p.agents))


def test_dead_agent_takes_only_none() -> None:
    e = env(task=HoseTask.from_map(GOAL_MAP))
    e.reset()
    e.step(0)  # collision: everybody terminates
    with pytest.raises(ValueError):
        e.step(NONE)


def test_step_before_reset() -> None:
    with pytest.raises(RuntimeError):
        env().step(NONE)
    with pytest.raises(RuntimeError):
        parallel_env().step({})


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_segment": -1.0}, "max_segment"),
        ({"slip": 2.0}, "slip"),
        ({"goal": (20, 0)}, "goal"),
        ({"no_such_field": 1}, "no_such_field"),
        ({"task": HoseTask(), "slip": 0.1}, "task"),
        ({"task": "paper"}, "task"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_configuration(kwargs: dict, field: str) -> None:
    for constructor in (env, parallel_env):
        with pytest.raises(ConfigError) as err:
            constructor(**kwargs)
        assert err.value.field == field


# --------------------------------------------------------------------------- spaces and attributes


def test_spaces_and_attributes() -> None:
    task = HoseTask(slip=0.1)
    for e in (env(task=task), parallel_env(task=task)):
        assert e.task is task
        assert e.metadata == {
            "render_modes": [],
            "name": "drrql_hose_v0",
            "is_parallelizable": True,
        }
        assert e.possible_agents == ["robot_1", "robot_2", "robot_3", "robot_4"]
        for agent in e.possible_agents:
            assert e.observation_space(agent) is e.observation_space(agent)
            assert e.action_space(agent) is e.action_space(agent)
            assert e.action_space(agent).n == 5
            space = e.observation_space(agent)
            assert space["offsets"].shape == (4, 2) and space["offsets"].dtype == np.int64
            assert space["cell"].shape == (2,) and space["flags"].dtype == np.int8
            np.testing.assert_array_equal(space["cell"].high, [10, 10])
            np.testing.assert_array_equal(space["offsets"].high[0], [20, 20])
        e.reset(seed=0)
        assert e.state().dtype == np.int64 and e.state().shape == (8,)
        assert e.state_space.contains(e.state())
        pos = e.positions
        pos[0] = (9, 9)
        np.testing.assert_array_equal(e.positions, task.start_positions)
        assert e.render() is None
        e.close()

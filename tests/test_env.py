"""Tests of the PettingZoo environments (drrql.envs.hose_v0, also drrql.env): conformance,
determinism, parity with HoseTask, observation options, action masks, infos, rendering."""

from __future__ import annotations

import subprocess
import sys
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

from drrql import OUTCOME_NAMES, VIOLATION_NAMES, ConfigError, HoseTask, rules
from drrql.constants import violation_names
from drrql.envs import hose_v0
from drrql.envs.hose_v0 import HoseAECEnv, HoseParallelEnv, env, parallel_env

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


def _names(violations: np.ndarray) -> tuple[str, ...]:
    """The class names of an info's fixed-shape violation array."""
    assert violations.shape == (4,) and violations.dtype == np.bool_
    return tuple(n for n, v in zip(VIOLATION_NAMES, violations, strict=True) if v)


def _check_info(task: HoseTask, info: dict, result) -> None:
    assert info["outcome"] == result.outcome
    assert _names(info["violations"]) == result.violations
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
    # after the end: no actions give five empty dicts (as PettingZoo's converted envs do)
    assert e.step({}) == ({}, {}, {}, {}, {})
    with pytest.raises(RuntimeError):
        e.step({"robot_1": NONE})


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
        info = e.infos[agent]
        assert set(info) == {
            "outcome", "violations", "state", "action_mask", "executed_action", "mover"
        }  # fmt: skip
        assert info["outcome"] == "ok" and info["state"] == e.task.encode(e.task.start)
        assert _names(info["violations"]) == () and not info["violations"].any()
        assert info["executed_action"] == NONE and info["mover"] == ""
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
    np.testing.assert_array_equal(e.infos["robot_2"]["violations"], [False, True, False, False])
    assert e.agent_selection == "robot_2"
    assert e.last()[1:3] == (-1.0, True)


def test_terminal_states_stay_inside_the_spaces() -> None:
    # the widest offset a violating state can have: two robots stepping apart at the grid's corners
    fields = {"half_width": 2, "start": [(-2, -2), (2, 1)], "goal": (2, -2), "max_segment": 6.0}
    p = parallel_env(**fields)
    p.reset()
    obs, _, terminations, _, infos = p.step({"robot_1": 3, "robot_2": 1})
    assert _names(infos["robot_1"]["violations"]) == ("out_of_bounds", "overstretch")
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
        ({"render_mode": "ansi"}, "render_mode"),
        ({"observation": "flat"}, "observation"),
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
            "render_modes": ["human", "rgb_array"],
            "render_fps": 4,
            "name": "drrql_hose_v0",
            # the AEC env may end an episode inside a cycle: not for aec_to_parallel
            "is_parallelizable": isinstance(e, HoseParallelEnv),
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
        with pytest.warns(UserWarning, match="render_mode"):
            assert e.render() is None
        e.close()


# --------------------------------------------------------------------------- observation options


def _walk(e, n_moves: int, seed: int):
    """Random local moves (masked half of the time, so that episodes last), resetting at the end;
    yields after every reset and every move."""
    rng = np.random.default_rng(seed)
    e.reset(seed=seed)
    yield
    for _ in range(n_moves):
        agent = e.agent_selection
        mask = e.infos[agent]["action_mask"]
        allowed = np.flatnonzero(mask) if rng.random() < 0.5 else np.arange(5)
        e.step(int(rng.choice(allowed)))
        yield
        if not e.agents or e.terminations[e.agent_selection] or e.truncations[e.agent_selection]:
            e.reset()
            yield


@pytest.mark.parametrize("observation", ["box", "masked"])
def test_box_observation_is_the_dict_flattened(observation: str) -> None:
    task = HoseTask(slip=0.2)
    d, b = env(task=task), env(task=task, observation=observation)
    n = task.n_robots
    space = b.observation_space("robot_1")
    box_space = space if observation == "box" else space["observation"]
    assert box_space.shape == (2 * n + 6,) and box_space.dtype == np.float32
    sl = b.observation_slices
    assert (sl["offsets"], sl["cell"], sl["flags"]) == (
        slice(0, 2 * n),
        slice(2 * n, 2 * n + 2),
        slice(2 * n + 2, 2 * n + 6),
    )
    dict_space = d.observation_space("robot_1")
    np.testing.assert_array_equal(box_space.high[sl["offsets"]], dict_space["offsets"].high.ravel())
    np.testing.assert_array_equal(box_space.low[sl["cell"]], dict_space["cell"].low)
    np.testing.assert_array_equal(box_space.high[sl["flags"]], [1, 1, 1, 1])
    np.testing.assert_array_equal(box_space.low[sl["flags"]], [0, 0, 0, 0])
    seen = 0
    for _ in zip(_walk(d, 400, 3), _walk(b, 400, 3), strict=True):
        np.testing.assert_array_equal(d.positions, b.positions)
        for agent in d.agents:
            od, ob = d.observe(agent), b.observe(agent)
            assert b.observation_space(agent).contains(ob)
            box = ob if observation == "box" else ob["observation"]
            assert box.dtype == np.float32 and box_space.contains(box)
            np.testing.assert_array_equal(box[sl["offsets"]], od["offsets"].ravel())
            np.testing.assert_array_equal(box[sl["cell"]], od["cell"])
            np.testing.assert_array_equal(box[sl["flags"]], od["flags"])
            if observation == "masked":
                np.testing.assert_array_equal(ob["action_mask"], b.infos[agent]["action_mask"])
            seen += 1
    assert seen > 1000


def test_box_bounds_contain_every_observation() -> None:
    """The widest states: robots off the grid's corners and far-apart segments, on a small grid."""
    fields = {"half_width": 2, "start": [(-2, -2), (2, 1)], "goal": (2, -2), "max_segment": 6.0}
    for joint in ({"robot_1": 3, "robot_2": 1}, {"robot_1": 2, "robot_2": 0}):
        p = parallel_env(observation="box", **fields)
        p.reset()
        obs, *_ = p.step(joint)
        for agent, o in obs.items():
            assert p.observation_space(agent).contains(o), o
    rng = np.random.default_rng(0)
    for half_width, half_height in ((1, 1), (3, 2), (9, 9)):
        task = HoseTask(
            half_width=half_width, half_height=half_height, start=[(1, 0)], goal=(0, 1), slip=0.3
        )
        p = parallel_env(task=task, observation="box")
        for episode in range(60):
            obs, _ = p.reset(seed=episode)
            while p.agents:
                for agent, o in obs.items():
                    assert p.observation_space(agent).contains(o), o
                obs, *_ = p.step({"robot_1": int(rng.integers(5))})
            for agent, o in obs.items():  # the terminal observation too
                assert p.observation_space(agent).contains(o), o


@pytest.mark.parametrize("observation", ["box", "masked"])
def test_api_with_other_observations(observation: str) -> None:
    api_test(env(observation=observation, slip=0.2), num_cycles=200)
    parallel_api_test(parallel_env(observation=observation), num_cycles=200)
    seed_test(lambda: env(observation=observation, slip=0.2))


# --------------------------------------------------------------------------- action masks, infos


@pytest.mark.parametrize("check_crossing", [True, False])
def test_action_mask_is_the_kernels_collision_and_crossing_check(check_crossing: bool) -> None:
    """On every state of long random walks: mask[d] == 0 exactly when the robot's single move d
    collides or crosses (the kernel's full local move, rules.local_move_into); none is always
    allowed; out_of_bounds and overstretch are not masked."""
    task = HoseTask(half_width=5, slip=0.1, check_crossing=check_crossing)  # a small grid
    e = env(task=task)
    lay, out = task.layout, np.empty((task.n_robots + 1, 2), dtype=np.int64)
    states, masked = set(), {"out_of_bounds": 0, "overstretch": 0, "masked": 0}
    for _ in _walk(e, 2000, 11):
        if not e.agents or any(e.terminations.values()):
            continue
        verts = task.vertices(e.positions)
        states.add(e.infos[e.agents[0]]["state"])
        for agent in e.agents:
            robot = e.possible_agents.index(agent)
            mask = e.infos[agent]["action_mask"]
            assert mask.dtype == np.int8 and mask.shape == (5,) and mask[NONE] == 1
            for d in range(4):
                _, bits = rules.local_move_into(verts, robot, d, lay, out)
                viol = violation_names(int(bits))
                blocked = "collision" in viol or "hose_crossing" in viol
                assert mask[d] == (0 if blocked else 1), (verts, robot, d, viol)
                masked["masked"] += blocked
                for name in ("out_of_bounds", "overstretch"):
                    masked[name] += name in viol and not blocked
            np.testing.assert_array_equal(mask[:4], 1 - e.observe(agent)["flags"])
    assert len(states) > 500
    assert all(count > 0 for count in masked.values()), masked  # each kind seen, only two masked


def test_action_mask_in_the_parallel_env() -> None:
    task = HoseTask()
    p = parallel_env(task=task)
    rng = np.random.default_rng(4)
    obs, infos = p.reset(seed=4)
    checked = 0
    for _ in range(300):
        pos = p.positions
        for agent, info in infos.items():
            robot = p.possible_agents.index(agent)
            flags = task.obstacle_flags(pos, robot) if all(task.in_grid(c) for c in pos) else None
            if flags is not None and p.agents:
                np.testing.assert_array_equal(info["action_mask"], [1 - f for f in flags] + [1])
                checked += 1
        joint = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in p.agents}
        obs, _, _, _, infos = p.step(joint)
        if not p.agents:
            obs, infos = p.reset()
    assert checked > 500


def test_infos_have_fixed_keys_and_shapes() -> None:
    aec_keys = {"outcome", "violations", "state", "action_mask", "executed_action", "mover"}
    e = env(slip=0.3)
    for _ in _walk(e, 600, 5):
        for info in e.infos.values():
            assert set(info) == aec_keys
            assert info["violations"].shape == (4,) and info["violations"].dtype == np.bool_
            assert info["action_mask"].shape == (5,) and info["action_mask"].dtype == np.int8
            assert isinstance(info["executed_action"], int) and isinstance(info["state"], int)
    p = parallel_env(slip=0.3)
    rng = np.random.default_rng(5)
    _, infos = p.reset(seed=5)
    for _ in range(300):
        for info in infos.values():
            assert set(info) == aec_keys - {"mover"}
            assert info["violations"].shape == (4,) and info["action_mask"].shape == (5,)
        _, _, _, _, infos = p.step({a: int(rng.integers(5)) for a in p.agents})
        if not p.agents:
            _, infos = p.reset()


def test_violations_are_not_shared_between_robots() -> None:
    e = env(task=HoseTask.from_map(GOAL_MAP))
    e.reset()
    e.step(0)  # collision
    e.infos["robot_1"]["violations"][:] = False
    assert e.infos["robot_2"]["violations"][1]


@pytest.mark.parametrize(
    "action", [2, np.int64(2), np.int8(2), np.uint16(2), np.array(2), np.array(2, dtype=np.int32)]
)
def test_integer_like_actions(action) -> None:
    """What Discrete(5).contains accepts, the envs accept (0-d arrays, NumPy integers)."""
    assert env().action_space("robot_1").contains(action)
    e = env()
    e.reset()
    e.step(action)
    assert e.infos["robot_1"]["executed_action"] == 2
    p = parallel_env()
    p.reset()
    _, _, _, _, infos = p.step({"robot_1": action})
    assert infos["robot_1"]["executed_action"] == 2


# --------------------------------------------------------------------------- rendering, names


def test_rgb_array_rendering() -> None:
    for e in (env(render_mode="rgb_array"), parallel_env(render_mode="rgb_array")):
        e.reset(seed=0)
        frame = e.render()
        assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
        assert frame.shape[0] > 300 and frame.shape[1] > 300 and frame.std() > 10
        if isinstance(e, HoseParallelEnv):
            e.step({"robot_1": 0, "robot_2": 0})
        else:
            e.step(1)
        moved = e.render()
        assert moved.shape == frame.shape and not np.array_equal(moved, frame)
        e.close()


def test_rgb_array_after_a_robot_left_the_grid() -> None:
    e = env(half_width=1, start=[(1, 0)], goal=(-1, 0), render_mode="rgb_array")
    e.reset()
    start = e.render()
    e.step(1)  # out of bounds: the robot is drawn off the grid, in a frame of the same size
    frame = e.render()
    assert frame.dtype == np.uint8 and frame.shape == start.shape
    for _ in e.agent_iter():
        e.step(None)
    assert e.render().shape == frame.shape  # still drawable after the episode


def test_human_rendering_without_a_display(monkeypatch) -> None:
    from drrql.envs import _render

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setattr(_render, "_warned_no_display", False)
    e = env(render_mode="human")
    with pytest.warns(UserWarning, match="no display"):
        e.reset()
    e.step(NONE)
    assert e.render() is None
    e.close()


def test_human_rendering_with_a_window(monkeypatch) -> None:
    """The window path, with a stand-in for the display check (pyplot on the Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    from drrql.envs import _render

    monkeypatch.setattr(_render, "display_available", lambda: True)
    monkeypatch.setattr(_render.Viewer, "show", lambda self, frame, fps: shown.append(frame))
    shown: list[np.ndarray] = []
    e = env(render_mode="human")
    e.reset()
    e.step(1)
    assert e.render() is None
    assert len(shown) == 3 and shown[0].dtype == np.uint8
    viewer = e._human._viewer
    assert viewer is not None and viewer.is_open
    e.close()
    assert not viewer.is_open


def test_versioned_modules_and_old_import_paths() -> None:
    import drrql.env
    import drrql.envs

    assert drrql.env.env is hose_v0.env and drrql.env.parallel_env is hose_v0.parallel_env
    assert drrql.env.HoseAECEnv is hose_v0.raw_env is HoseAECEnv
    assert isinstance(hose_v0.env(), HoseAECEnv)
    assert isinstance(hose_v0.parallel_env(), HoseParallelEnv)
    assert drrql.envs.__doc__


def test_envs_do_not_import_matplotlib() -> None:
    code = (
        "import sys, drrql, drrql.env, drrql.envs.hose_v0 as m; e = m.env(render_mode='rgb_array');"
        " e.reset(); e.step(4); print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

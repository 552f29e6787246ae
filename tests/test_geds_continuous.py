"""The continuous-action GEDS environments: PettingZoo's API tests and the four classes."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

from drrql.envs import geds_hose_continuous_v0 as cont
from drrql.errors import ConfigError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
#: Two robots along +x: the tip 4 cells from the source, the goal two cells above it.
LINE = {"start": ((2, 0), (4, 0)), "goal": (4, 2)}


def test_api_tests_pass():
    api_test(cont.env(), num_cycles=8)
    parallel_api_test(cont.parallel_env(), num_cycles=8)
    aec, par = cont.env(), cont.parallel_env()
    assert aec.metadata["is_parallelizable"] is False and par.metadata["is_parallelizable"]
    assert aec.metadata["name"] == "drrql_geds_hose_continuous_v0"


def test_spaces_and_observation():
    e = cont.parallel_env(**LINE)
    obs, infos = e.reset(seed=0)
    space = e.observation_space("robot_2")
    assert space.shape == (cont.N_FEATURES + 2,) and e.action_space("robot_2").shape == (2,)
    o1, o2 = obs["robot_1"], obs["robot_2"]
    np.testing.assert_allclose(o1[0:4], [2, 0, 2, 0])  # position, offset from the source
    np.testing.assert_allclose(o1[4:7], [2, 0, 1])  # successor's offset, has a successor
    np.testing.assert_allclose(o2[4:7], [0, 0, 0])  # the tip has none
    np.testing.assert_allclose(o2[15:17], [0, 2])  # the goal from the tip
    assert o1[cont.N_FEATURES] == 1 and o2[cont.N_FEATURES + 1] == 1
    assert abs(o1[13]) > 0.5  # a piece of 4 cells over a 2-cell chord bulges
    assert infos["robot_1"]["outcome"] == "ok" and infos["robot_1"]["tip_distance"] == 2.0


def _run(e, moves):
    e.reset(seed=0)
    out = None
    for actions in moves:
        out = e.step(actions)
    return out


def test_the_four_classes_and_the_goal():
    e = cont.parallel_env(**LINE)
    # the tip pulled away along the line: both pieces straight, then longer than L
    *_, infos = _run(e, [{"robot_2": (1.0, 0.0)}] * 3)
    assert infos["robot_2"]["outcome"] == "overstretch"
    assert infos["robot_2"]["strain"].max() > 0.015
    *_, infos = _run(e, [{"robot_1": (1.0, 0.0), "robot_2": (-0.8, 0.0)}])
    assert infos["robot_1"]["outcome"] == "collision"
    far = cont.parallel_env(start=((1, 0), (2, 0)), goal=(-2, -2), half_width=2)
    *_, infos = _run(far, [{"robot_2": (1.0, 0.0)}])
    assert infos["robot_1"]["outcome"] == "out_of_bounds"
    _, rewards, terms, _, infos = _run(e, [{"robot_2": (0.0, 1.0)}, {"robot_2": (0.0, 0.8)}])
    assert infos["robot_1"]["outcome"] == "goal" and terms["robot_1"]
    assert rewards["robot_1"] == 10.0


def test_shaped_reward_is_the_potential_difference():
    sparse, shaped = cont.parallel_env(**LINE), cont.parallel_env(**LINE, reward="shaped")
    step = [{"robot_2": (0.0, 0.5)}]
    _, r_sparse, *_ = _run(sparse, step)
    _, r_shaped, *_ = _run(shaped, step)
    assert r_sparse["robot_1"] == 0.0
    assert r_shaped["robot_1"] == pytest.approx(0.5 / 2.0)  # half a cell of the 2 to go


def test_round_robin_turns_and_bad_actions():
    e = cont.env(**LINE)
    e.reset(seed=0)
    assert e.agent_selection == "robot_1"
    e.step(np.array([0.0, 0.5], dtype=np.float32))
    assert e.agent_selection == "robot_2"
    np.testing.assert_allclose(e.positions[0], [2.0, 0.5])
    with pytest.raises(ValueError, match="action"):
        e.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="reward"):
        cont.env(reward="dense")
    for bad in ("ab", [True, False], [0.5, "x"]):
        with pytest.raises(ValueError, match="action: .* pair of numbers"):
            e.step(bad)


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_step", True), ("max_step", 0.0), ("goal_radius", np.inf), ("robot_diameter", "1")],
)
def test_a_bad_size_is_a_named_error(field, value):
    with pytest.raises(ConfigError, match=f"^{field}: .*finite number > 0"):
        cont.env(**{field: value})


def test_numpy_numbers_are_sizes():
    e = cont.parallel_env(max_step=np.float32(0.5), goal_radius=np.int64(1))
    assert (e.max_step, e.goal_radius) == (0.5, 1.0)


def test_a_start_that_is_already_over_is_refused():
    with pytest.raises(ConfigError, match="^robot_diameter: .*collide at the start"):
        cont.env(robot_diameter=2.0)
    with pytest.raises(ConfigError, match="^goal_radius: .*the tip starts"):
        cont.env(goal_radius=10.0)

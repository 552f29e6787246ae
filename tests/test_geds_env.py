"""The GEDS hose world: grid vocabulary, overstretch mapping, crossings, state codes."""

from __future__ import annotations

import numpy as np
import pytest

from drrql.constants import DOWN, HOSE_CROSSING_BIT, NONE, OK, OUTCOME_NAMES, RIGHT, UP
from drrql.errors import ConfigError
from drrql.geds.env import GedsHoseWorld, strain_threshold
from drrql.geds.readout import CELL
from drrql.task import HoseTask


@pytest.fixture(scope="module")
def paper_world():
    return GedsHoseWorld(HoseTask())


def test_none_move_is_ok(paper_world):
    w = paper_world
    w.reset()
    outcome, bits, reward = w.local_move(0, NONE)
    assert (outcome, bits, reward) == (OK, 0, 0.0)
    assert np.array_equal(w.positions, w.task.start_positions)
    assert w.piece_strain().max() < w.max_strain
    rp = w.hose.robot_points() / CELL
    assert np.abs(rp - w.task.start_positions).max() < 0.05  # robots hold their cells


def test_threshold_mapping():
    # L = 4: the shortest overstretched chord is sqrt(17); half its mean strain 3.08 %
    assert strain_threshold(HoseTask()) == pytest.approx(0.5 * (17**0.5 / 4 - 1))
    # L = 2: half of sqrt(5)/2 - 1 = 11.8 % would exceed what the robots can pull (F_max / ES)
    short = HoseTask(start=((1, 0), (2, 0)), goal=(-2, -2), max_segment=2.0)
    assert strain_threshold(short) == pytest.approx(0.5 * 1e3 / (1e7 * np.pi * 0.05**2 / 4))


def test_minimal_grid_overstretch_is_overstretch_on_geds():
    task = HoseTask(start=((4, 0), (8, 0)), goal=(-2, -2))
    assert task.local_move(task.start_positions, 1, UP).outcome == "overstretch"  # chord √17
    w = GedsHoseWorld(task)
    outcome, bits, reward = w.local_move(1, UP)
    assert OUTCOME_NAMES[outcome] == "overstretch"
    assert reward == -1.0
    assert w.piece_strain().max() > w.max_strain


def test_taut_legal_pieces_are_not_overstretch():
    # two pieces of chord exactly L with a 90° corner at robot 1: legal on the grid and on GEDS
    task = HoseTask(start=((4, 0), (4, 3)), goal=(-2, -2))
    w = GedsHoseWorld(task)
    assert task.local_move(task.start_positions, 1, UP).outcome == "ok"
    outcome, _, _ = w.local_move(1, UP)
    assert OUTCOME_NAMES[outcome] == "ok"
    assert w.piece_strain().max() < w.max_strain


def test_robot_stepping_over_the_hose_is_a_crossing():
    # piece 1 runs taut from the source to (3, 2); robot 2 at (1, 0) steps up over it
    task = HoseTask(start=((3, 2), (1, 0)), goal=(-2, -2), max_segment=3.6056)
    assert task.local_move(task.start_positions, 1, UP).outcome == "hose_crossing"
    w = GedsHoseWorld(task)
    assert OUTCOME_NAMES[w.local_move(1, UP)[0]] == "hose_crossing"
    w.reset()
    assert OUTCOME_NAMES[w.local_move(1, DOWN)[0]] == "ok"  # away from the hose
    off = GedsHoseWorld(task.replace(check_crossing=False))
    assert OUTCOME_NAMES[off.local_move(1, UP)[0]] == "ok"  # not checked, as on the grid


def test_bounds_and_collision_come_from_the_cells():
    task = HoseTask(half_width=4, start=((1, 0), (2, 0), (4, 0)), goal=(-2, -2))
    w = GedsHoseWorld(task)
    assert OUTCOME_NAMES[w.local_move(2, RIGHT)[0]] == "out_of_bounds"
    w.reset()
    assert OUTCOME_NAMES[w.local_move(0, RIGHT)[0]] == "collision"


def test_states_encode_to_the_grid_codes(paper_world):
    w, task = paper_world, paper_world.task
    w.reset()
    grid = task.start_positions
    rng = np.random.default_rng(3)
    checked = 0
    for t in range(40):
        robot, action = t % task.n_robots, int(rng.integers(5))
        g = task.local_move(grid, robot, action)
        outcome, bits, _ = w.local_move(robot, action)
        assert np.array_equal(w.positions, g.positions)
        if outcome != OK or g.outcome != "ok":
            w.reset()
            grid = task.start_positions
            continue
        grid = g.positions
        assert w.code() == task.encode(grid)
        assert w.flags(robot) == sum(b << d for d, b in enumerate(task.obstacle_flags(grid, robot)))
        checked += 1
    assert checked >= 10
    assert w.shape(50).shape == (50, 2)


def test_geds_pettingzoo_env_passes_the_api_test():
    """The GEDS hose behind PettingZoo's AEC API: the grid env's spaces and infos, GEDS moves."""
    from pettingzoo.test import api_test

    from drrql.geds.env import geds_env

    env = geds_env()
    api_test(env, num_cycles=8)
    env.reset(seed=0)
    env.step(4)  # robot 1 does none: ok on the grid and on the hose
    assert env.infos["robot_2"]["outcome"] == "ok"
    assert env.world.moves >= 1


def test_geds_pictures(tmp_path):
    from PIL import Image

    from drrql import HoseTask
    from drrql.geds.env import GedsHoseWorld
    from drrql.geds.pictures import save_episode_gif, save_png

    world = GedsHoseWorld(HoseTask(), n_control=16)
    png = save_png(world, tmp_path / "start.png")
    assert Image.open(png).size[0] > 100
    gif = save_episode_gif(world, [3, 3, 0, 3, 4, 4], tmp_path / "episode.gif")
    with Image.open(gif) as im:
        assert im.n_frames >= 2
    assert not list(tmp_path.glob(".*"))


def test_geds_parallel_env_passes_the_api_test_and_joint_equals_local():
    from pettingzoo.test import parallel_api_test

    from drrql import HoseTask
    from drrql.geds.env import GedsHoseWorld, geds_parallel_env

    parallel_api_test(geds_parallel_env(), num_cycles=6)
    # a round-robin move is the joint move with none elsewhere, on the hose as on the grid
    a, b = GedsHoseWorld(HoseTask(), n_control=16), GedsHoseWorld(HoseTask(), n_control=16)
    for robot, action in ((3, 3), (2, 0), (0, 1)):
        joint = [4, 4, 4, 4]
        joint[robot] = action
        assert a.local_move(robot, action) == b.move(joint)
        assert (a.positions == b.positions).all()


# --------------------------------------------------------------------------- the PettingZoo modules


def test_geds_versioned_module_and_old_names():
    import drrql.geds.env as old
    from drrql.envs import geds_hose_v0

    assert old.geds_env is geds_hose_v0.env and old.geds_parallel_env is geds_hose_v0.parallel_env
    assert old.GedsAECEnv is geds_hose_v0.raw_env is geds_hose_v0.GedsAECEnv
    assert old.GedsParallelEnv is geds_hose_v0.GedsParallelEnv
    with pytest.raises(AttributeError):
        _ = old.no_such_name
    aec, par = geds_hose_v0.env(n_control=16), geds_hose_v0.parallel_env(n_control=16)
    assert aec.metadata["name"] == par.metadata["name"] == "drrql_geds_hose_v0"
    assert aec.metadata["is_parallelizable"] is False  # episodes may end inside a cycle
    assert par.metadata["is_parallelizable"] is True
    assert aec.metadata["render_modes"] == ["human", "rgb_array"]
    assert aec.world.params.n_ctrl == 17  # 16 rounded to 4 hinged pieces of 2 spans


def test_geds_box_observations_masks_and_infos():
    from drrql.envs import geds_hose_v0

    e = geds_hose_v0.env(n_control=16, observation="box", slip=0.2)
    e.reset(seed=1)
    rng = np.random.default_rng(1)
    sl = e.observation_slices
    outcomes = set()
    for _ in range(40):
        for agent in e.agents:
            obs, info = e.observe(agent), e.infos[agent]
            assert e.observation_space(agent).contains(obs) and obs.dtype == np.float32
            np.testing.assert_array_equal(info["action_mask"][:4], 1 - obs[sl["flags"]])
            assert info["action_mask"][NONE] == 1 and info["action_mask"].dtype == np.int8
            assert info["violations"].shape == (4,) and info["violations"].dtype == np.bool_
            robot = e.possible_agents.index(agent)
            assert tuple(obs[sl["flags"]] == 1) == tuple(
                bool(e.world.flags(robot) >> d & 1) for d in range(4)
            )
        agent = e.agent_selection
        e.step(int(rng.choice(np.flatnonzero(e.infos[agent]["action_mask"]))))
        info = e.infos[e.agent_selection]
        outcomes.add(info["outcome"])
        assert info["violations"].any() == (info["outcome"] not in ("ok", "goal"))
        if any(e.terminations.values()) or any(e.truncations.values()):
            e.reset()
    assert "ok" in outcomes


def test_geds_rgb_array_draws_the_spline():
    from drrql.envs import geds_hose_v0

    p = geds_hose_v0.parallel_env(n_control=16, render_mode="rgb_array")
    p.reset()
    first = p.render()
    assert first.ndim == 3 and first.shape[2] == 3 and first.dtype == np.uint8
    p.step({"robot_4": 3})
    second = p.render()
    assert second.shape == first.shape and not np.array_equal(first, second)
    p.close()


def test_hinged_world_layout_and_start():
    """Hinged by default: C0 joints at the robots, 6 spans per piece (33 control points for
    N = 4), the start unstrained and simple; the smooth hose keeps its control points exact."""
    w = GedsHoseWorld(HoseTask())
    assert (w.attachment, w.params.pieces, w.params.n_ctrl) == ("hinged", 4, 33)
    assert w.self_intersects() is False
    assert np.abs(w.piece_strain()).max() < 1e-3
    assert w.arrays.piece_rest == pytest.approx(np.full(4, 4 * CELL))
    smooth = GedsHoseWorld(HoseTask(), attachment="smooth", n_control=20)
    assert (smooth.params.pieces, smooth.params.n_ctrl) == (1, 20)
    with pytest.raises(ValueError, match="attachment"):
        GedsHoseWorld(HoseTask(), attachment="glued")
    with pytest.raises(ValueError, match="flags"):
        GedsHoseWorld(HoseTask(), flags="cells")


@pytest.mark.parametrize(
    ("attachment", "n_control"),
    [
        ("hinged", "x"),
        ("hinged", True),
        ("hinged", 0),
        ("smooth", 3),
        ("smooth", 0),
        ("smooth", 4.0),
    ],
)
def test_a_bad_n_control_is_a_named_error(attachment, n_control):
    """An integer ≥ 1 (hinged) or ≥ degree + 1 = 4 (smooth, one span); not a bool or a float."""
    with pytest.raises(ConfigError, match="n_control"):
        GedsHoseWorld(HoseTask(), attachment=attachment, n_control=n_control)


def test_an_unknown_argument_names_the_environments_own_arguments():
    from drrql.envs import geds_hose_continuous_v0, geds_hose_v0

    with pytest.raises(ConfigError, match="unknown argument.*n_control, render_mode, observati"):
        geds_hose_v0.env(reward="shaped")
    with pytest.raises(ConfigError, match="^observation: unknown argument.*max_step"):
        geds_hose_continuous_v0.env(observation="box")


def test_slack_piece_settles_on_the_pinned_elastica():
    """Between two hinges, a slack piece carries only an axial force, so its rest shape is
    Euler's pinned elastica. The predictor puts it there; the solve moves it by less than 1 % of
    its length (a check of the spline hose against the analytic answer) in a few iterations."""
    from drrql.geds.elastica import elastica_points

    task = HoseTask(start=((2, 0), (4, 0)), goal=(-2, -2), check_crossing=False)
    w = GedsHoseWorld(task)  # both pieces: chord 2 cells of rest length 4 (ratio 0.5)
    ell = 4 * CELL
    pts = w.hose.point_at(np.linspace(0, 0.5, 41))
    s = np.linspace(0, 1, 41)
    want = elastica_points(0.5, s) * ell
    # the first piece from the source along +x, bulging to one side
    got = pts.copy()
    got[:, 1] *= np.sign(got[20, 1])
    assert np.abs(got - want).max() < 0.01 * ell
    it0 = w.arrays.counters[2]
    outcome, _, _ = w.local_move(1, UP)
    assert outcome == OK and w.arrays.counters[2] - it0 <= 8


def test_spline_flags_see_the_hose_the_grid_flags_miss():
    """Robot 2 below the slack loop of piece 1: the grid's flags (straight segments) see nothing
    in the way up, the spline's see the loop; both see robots on neighbouring cells."""
    task = HoseTask(start=((2, -1), (1, -2), (-2, -2)), goal=(-3, -3), half_width=6,
                    max_segment=3.0)  # fmt: skip
    grid = GedsHoseWorld(task)
    spline = GedsHoseWorld(task, flags="spline")
    for robot in range(3):
        g, s = grid.flags(robot), spline.flags(robot)
        assert s == spline.spline_flags(robot)
        occupied = 0
        for d, (dx, dy) in enumerate(((0, 1), (1, 0), (0, -1), (-1, 0))):
            cell = task.start_vertices[robot + 1] + (dx, dy)
            if any((cell == other).all() for other in task.start_vertices[1:]):
                occupied |= 1 << d
        assert g & occupied == occupied and s & occupied == occupied
    assert (grid.flags(1), spline.flags(1)) == (0, 1 << UP)
    assert grid.local_move(1, UP)[1] & HOSE_CROSSING_BIT  # the swept path (and an overstretch)

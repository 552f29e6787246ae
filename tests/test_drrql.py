"""D-RR-QL family: hand-checked updates, value iteration, vetoes, variants, save/load."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drrql import HoseTask
from drrql.config import LearnerConfig, RunConfig
from drrql.constants import NONE
from drrql.explore import epsilon_greedy, greedy, softmax
from drrql.learners.base import TRAIN_GOALS
from drrql.learners.round_robin import RoundRobinLearner
from drrql.search import fewest_round_robin_moves
from drrql.tables import find_or_insert
from drrql.vetoes import module_keys

# Two robots in a line; everybody always goes up (ε = 0, greedy, ties to the lowest action = up):
# t0 R1 (1,1), t1 R2 (2,1), t2 R1 (1,2), t3 R2 (2,2), t4 R1 (1,3): segment 1 = √10 > 2.5.
SCRIPT_TASK = HoseTask(half_width=3, start=[(1, 0), (2, 0)], goal=(-3, -3), max_segment=2.5)
GREEDY_UP = dict(
    exploration="epsilon", epsilon0=0.0, epsilon_min=0.0, tie_break="lowest", episodes=1
)


def scripted(learner: str = "drrql", **fields) -> RoundRobinLearner:
    cfg = LearnerConfig(learner=learner, **{**GREEDY_UP, **fields})
    agent = RoundRobinLearner(SCRIPT_TASK, cfg)
    agent.train(0, 1, np.random.default_rng(0))
    return agent


S0 = [(1, 0), (2, 0)]
S1 = [(1, 1), (2, 0)]
S2 = [(1, 1), (2, 1)]
S3 = [(1, 2), (2, 1)]
S4 = [(1, 2), (2, 2)]


def test_scripted_episode_is_what_the_comment_says():
    up = 0
    pos = S0
    for t, want in enumerate([S1, S2, S3, S4]):
        result = SCRIPT_TASK.local_move(pos, t % 2, up)
        assert result.outcome == "ok" and [tuple(p) for p in result.positions] == want
        pos = want
    assert SCRIPT_TASK.local_move(pos, 0, up).outcome == "overstretch"


def test_communication_free_n_step_target_by_hand():
    """Eq. 12 with α = 0.1, γ = 0.9, N = 2: only the two updates that see the −1 move."""
    agent = scripted()
    q = agent.q_values
    assert q(0, S0)[0] == 0.0  # target r0 + γ r1 + γ² max Q1(s2) = 0
    assert q(1, S1)[0] == 0.0
    assert q(0, S2)[0] == 0.0  # target r2 + γ r3 + γ² max Q1(s4) = 0
    assert q(1, S3)[0] == pytest.approx(0.1 * (0.0 + 0.9 * -1.0))  # r3 + γ r4, episode ended
    assert q(0, S4)[0] == pytest.approx(0.1 * -1.0)  # r4 alone
    assert agent.visited_states() == 5


def test_communicating_one_step_target_by_hand():
    agent = scripted("drrql-comm", vetoes=False)
    assert agent.q_values(0, S4)[0] == pytest.approx(-0.1)
    for robot, pos in ((0, S0), (1, S1), (0, S2), (1, S3)):
        assert agent.q_values(robot, pos)[0] == 0.0


def test_traces_by_hand():
    """λ = 0.5, replacing traces decayed by γ^N λ per update: the −1 at the end reaches robot 1's
    earlier pairs with weights γ²λ and (γ²λ)²; robot 2's pairs see −0.9 at the end."""
    lam = 0.5
    agent = scripted(lam=lam)
    decay = 0.9**2 * lam
    assert agent.q_values(0, S4)[0] == pytest.approx(-0.1)
    assert agent.q_values(0, S2)[0] == pytest.approx(-0.1 * decay)
    assert agent.q_values(0, S0)[0] == pytest.approx(-0.1 * decay**2)
    assert agent.q_values(1, S3)[0] == pytest.approx(-0.09)
    assert agent.q_values(1, S1)[0] == pytest.approx(-0.09 * decay)


def test_authors_code_departures_by_hand():
    """No update on failure: Q stays 0 everywhere; the failing pair is vetoed instead."""
    agent = scripted("drrql-msav", update_on_failure=False)
    assert all(agent.q_values(r, p)[0] == 0.0 for r, p in ((0, S4), (1, S3)))
    verts = SCRIPT_TASK.vertices(S4)
    lay, di = SCRIPT_TASK.layout, SCRIPT_TASK.disc_index
    stretch, _, bounds = module_keys(verts, 0, 0, lay, di, agent.vetoes.base)
    assert agent.vetoes.fails[0, stretch, 0] == 1
    assert agent.vetoes.fails[0, bounds, 0] == 0


# The same two robots with the goal at (2, 2): robot 2's move at t3 (S3 -> S4) reaches it.
GOAL_TASK = HoseTask(half_width=3, start=S0, goal=(2, 2), max_segment=2.5)


@pytest.mark.parametrize("bootstrap", [True, False])
@pytest.mark.parametrize("row_at_s3", [True, False])
def test_goal_bootstrap_target_by_hand(bootstrap, row_at_s3):
    """authors-code's goal bootstrap: robot 1's last window (opened at S2) closes at the goal
    with r2 + γ r3 + γ max_a Q_1(S3), S3 the state after its own last move, looked up (0 when it
    has no row there, and no row is created); robot 2, whose move reached the goal, uses r3
    alone. α = 0.1, γ = 0.9, R_goal = 10; max_a Q_1(S3) = 2 where a row is planted."""
    cfg = LearnerConfig(learner="drrql", goal_bootstrap=bootstrap, **GREEDY_UP)
    agent = RoundRobinLearner(GOAL_TASK, cfg)
    table = agent.table
    if row_at_s3:
        table.reserve(1)
        row, _ = find_or_insert(table.keys, table.rowmap, table.size, 0, GOAL_TASK.encode(S3))
        table["q"][0, row] = [0.5, 2.0, -1.0, 0.0, 0.0]
    agent.train(0, 1, np.random.default_rng(0))
    assert agent.counters[TRAIN_GOALS] == 1
    bootstrap_term = 0.9 * 2.0 if bootstrap and row_at_s3 else 0.0
    assert agent.q_values(0, S2)[0] == pytest.approx(0.1 * (0.9 * 10.0 + bootstrap_term))
    assert agent.q_values(1, S3)[0] == pytest.approx(0.1 * 10.0)
    assert agent.q_values(0, S0)[0] == 0.0 and agent.q_values(1, S1)[0] == 0.0
    assert agent.visited_states() == 4 + row_at_s3  # S0, S2 (robot 1) and S1, S3 (robot 2)


# ------------------------------------------------------------------ value iteration


def value_iteration(task: HoseTask, gamma: float, sweeps: int = 500) -> dict:
    """Q*(s, a, i) of the round-robin MDP from the start (infinite horizon: truncation bootstraps)."""
    n = task.n_robots
    start = (task.encode(task.start_positions), 0)
    transitions, frontier, seen = {}, [start], {start}
    while frontier:
        code, i = frontier.pop()
        pos = task.decode(code)
        for a in range(5):
            result = task.local_move(pos, i, a)
            nxt = None if result.terminal else (task.encode(result.positions), (i + 1) % n)
            transitions[(code, i, a)] = (result.reward, nxt)
            if nxt is not None and nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    q = dict.fromkeys(transitions, 0.0)
    for _ in range(sweeps):
        for key, (r, nxt) in transitions.items():
            q[key] = r + (0.0 if nxt is None else gamma * max(q[(*nxt, b)] for b in range(5)))
    return q


TINY = HoseTask(half_width=2, start=[(1, 0)], goal=(-1, 1), max_segment=2.0, max_cycles=30)
TINY2 = HoseTask(half_width=2, start=[(1, 0), (1, 1)], goal=(-1, 1), max_segment=1.5, max_cycles=20)


@pytest.mark.parametrize("task", [TINY, TINY2], ids=["n1", "n2"])
@pytest.mark.parametrize("learner", ["centralized", "drrql-comm", "drrql"])
def test_q_values_converge_to_value_iteration(task, learner):
    q_star = value_iteration(task, 0.9)
    # near-uniform exploration throughout (τ = 50): Q-learning is off-policy, so every value converges
    cfg = LearnerConfig(
        learner=learner, vetoes=False, episodes=8000, alpha=0.3, tau0=50.0, tau_min=50.0
    )
    if learner == "drrql" and task.n_robots > 1:
        pytest.skip("communication-free N-step values follow the behaviour policy inside a cycle")
    agent = RoundRobinLearner(task, cfg)
    agent.train(0, cfg.episodes, np.random.default_rng(1))
    # every action's value at the start, and the optimal value and action along the optimal path
    code = task.encode(task.start_positions)
    pos, i = task.start_positions, 0
    for step in range(20):
        got = agent.q_values(i, pos)
        want = np.array([q_star[(code, i, a)] for a in range(5)])
        if step == 0:
            np.testing.assert_allclose(got, want, atol=0.02)
        assert got.max() == pytest.approx(want.max(), abs=0.02)
        assert want[int(np.argmax(got))] == pytest.approx(want.max())
        a = int(np.argmax(want))
        result = task.local_move(pos, i, a)
        if result.terminal:
            assert result.outcome == "goal"
            break
        pos, i = result.positions, (i + 1) % task.n_robots
        code = task.encode(pos)
    else:
        pytest.fail("the optimal path did not reach the goal")


@pytest.mark.parametrize("task", [TINY, TINY2], ids=["n1", "n2"])
def test_communication_free_greedy_policy_is_optimal(task):
    q_star = value_iteration(task, 0.9)
    v_star = max(q_star[(task.encode(task.start_positions), 0, a)] for a in range(5))
    cfg = LearnerConfig(learner="drrql-msav", episodes=3000, alpha=0.2, tau0=2.0)
    agent = RoundRobinLearner(task, cfg)
    agent.train(0, cfg.episodes, np.random.default_rng(2))
    ret, outcome, moves = agent.evaluate("round_robin", 30, np.random.default_rng(0))
    assert outcome == 1  # goal
    assert ret == pytest.approx(v_star)
    assert moves == fewest_round_robin_moves(task).length  # the breadth-first optimum


def test_centralized_equals_communicating_on_identical_draws():
    results = {}
    for learner in ("centralized", "drrql-comm"):
        cfg = LearnerConfig(learner=learner, episodes=300)
        agent = RoundRobinLearner(HoseTask(), cfg)
        agent.train(0, 300, np.random.default_rng(5))
        results[learner] = agent
    a, b = results["centralized"], results["drrql-comm"]
    assert a.local_moves == b.local_moves and a.tip_cells == b.tip_cells
    n = 4
    codes = a.table.visited_keys(0)
    for key in codes[:: max(1, len(codes) // 300)]:
        code, robot = divmod(int(key), n)
        pos = HoseTask().decode(code)
        np.testing.assert_array_equal(a.q_values(robot, pos), b.q_values(robot, pos))


# ------------------------------------------------------------------ vetoes


def test_a_vetoed_pair_is_never_tried_again():
    """Deterministic task, threshold 0: after its first failure a pair is never chosen again, by
    Safe Soft-Max or greedily, so no failure count ever exceeds one."""
    cfg = LearnerConfig(episodes=1500)
    agent = RoundRobinLearner(HoseTask(), cfg)
    rng = np.random.default_rng(3)
    agent.train(0, 1500, rng)
    for policy in ("round_robin", "composed"):
        agent.evaluate(policy, 120, rng)
    assert agent.vetoes.fails.max() == 1
    assert agent.vetoes.fails.sum() > 100
    assert agent.vetoes.fails[..., NONE].sum() == 0


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=5, max_size=5),
    st.integers(0, 15),
    st.floats(0.01, 10),
    st.integers(0, 2**31),
)
def test_selection_never_picks_a_disallowed_action(values, vetoed, tau, seed):
    q = np.array(values)
    allowed = (~vetoed & 0b1111) | (1 << NONE)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        for a in (
            softmax(q, allowed, tau, rng),
            epsilon_greedy(q, allowed, 0.5, rng, False),
            greedy(q, allowed, rng, True),
            greedy(q, allowed, rng, False),
        ):
            assert allowed >> a & 1


def test_softmax_is_stable_at_tiny_temperature():
    q = np.array([1000.0, -1000.0, 999.0, 0.0, 1000.0])
    rng = np.random.default_rng(0)
    picks = {softmax(q, 0b11111, 1e-6, rng) for _ in range(200)}
    assert picks == {0, 4}


# ------------------------------------------------------------------ save / load


@pytest.mark.parametrize("learner", ["drrql-msav", "centralized"])
def test_loaded_tables_continue_exactly(learner):
    config = RunConfig.from_overrides(
        {"learner": learner, "episodes": 800, "lam": 0.9 if learner == "drrql-msav" else 0.0}
    )
    task, cfg = config.task, config.learner
    straight = RoundRobinLearner(task, cfg)
    rng = np.random.default_rng(11)
    straight.train(0, 800, rng)

    first = RoundRobinLearner(task, cfg)
    rng = np.random.default_rng(11)
    first.train(0, 400, rng)
    saved = {k: v.copy() for k, v in first.state_arrays().items()}
    rng_state = rng.bit_generator.state
    resumed = RoundRobinLearner(task, cfg, rows=16)
    resumed.load_state_arrays(saved)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    resumed.train(400, 800, rng2)

    a, b = straight.state_arrays(), resumed.state_arrays()
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_load_refuses_other_format_versions():
    agent = RoundRobinLearner(TINY, LearnerConfig())
    arrays = agent.state_arrays()
    arrays["format_version"] = np.array(99)
    with pytest.raises(ValueError, match="format_version"):
        agent.load_state_arrays(arrays)

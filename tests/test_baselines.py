"""The joint-action baselines (drrql.learners.joint): variable elimination against brute
force, each learner against breadth-first search on tiny tasks, D-QL's monotone values and the
climbing game, the protocol, and save/load."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from drrql import HoseTask
from drrql.config import LearnerConfig, RunConfig
from drrql.constants import GOAL, N_ACTIONS
from drrql.errors import ConfigError
from drrql.learners import registry
from drrql.learners.joint.coordinated_rl import CoordinatedRLearner
from drrql.learners.joint.independent import DistributedQLearner, dql_update, hysteretic_update
from drrql.learners.joint.team_ql import TeamQLearner
from drrql.learners.variable_elimination import VEPlan, min_degree_order
from drrql.protocol import make_learner, train

NAMES = ("team-ql", "distributed-ql", "coordinated-rl", "hysteretic-ql")
ONE_ROBOT = HoseTask(half_width=2, start=[(1, 0)], goal=(-1, 0), max_segment=2.0, max_cycles=20)
TWO_ROBOTS = HoseTask(
    half_width=2, start=[(1, 0), (2, 0)], goal=(0, 2), max_segment=2.0, max_cycles=20
)
TWO_ROBOT_FIELDS = {
    "half_width": 2,
    "start": [(1, 0), (2, 0)],
    "goal": (0, 2),
    "max_segment": 2.0,
    "max_cycles": 20,
}


# --------------------------------------------------------------------------- helpers


def fewest_joint_steps(task: HoseTask) -> int | None:
    """Breadth-first search over concurrent joint moves (HoseTask.move): the optimum length."""
    start = tuple(map(tuple, task.start_positions))
    depth = {start: 0}
    queue = deque([start])
    while queue:
        s = queue.popleft()
        for actions in itertools.product(range(N_ACTIONS), repeat=task.n_robots):
            result = task.move(s, actions)
            if result.outcome == "goal":
                return depth[s] + 1
            if result.outcome != "ok":
                continue
            t = tuple(map(tuple, result.positions))
            if t not in depth:
                depth[t] = depth[s] + 1
                queue.append(t)
    return None


def brute_force(n_vars, scopes, values):
    """All 5^n joint values of Σ_f values_f(a_f), in joint-index order (variable 0 fastest)."""
    offsets = np.cumsum([0] + [N_ACTIONS ** len(s) for s in scopes])
    out = []
    for rev in itertools.product(range(N_ACTIONS), repeat=n_vars):
        a = rev[::-1]
        total = 0.0
        for f, s in enumerate(scopes):
            idx = sum(a[v] * N_ACTIONS**m for m, v in enumerate(s))
            total += values[offsets[f] + idx]
        out.append(total)
    return np.array(out)


@st.composite
def factor_graphs(draw):
    """A random factor graph: n variables, factors of arity 1–3, values, two orders."""
    n = draw(st.integers(1, 5))
    scope = st.lists(st.integers(0, n - 1), min_size=1, max_size=min(3, n), unique=True)
    scopes = draw(st.lists(scope, min_size=1, max_size=6))
    seed = draw(st.integers(0, 2**32 - 1))
    integer = draw(st.booleans())  # small integers make ties
    order1 = draw(st.permutations(range(n)))
    order2 = draw(st.permutations(range(n)))
    size = sum(N_ACTIONS ** len(s) for s in scopes)
    rng = np.random.default_rng(seed)
    values = rng.integers(-2, 3, size).astype(float) if integer else rng.normal(0, 3, size)
    return n, [tuple(s) for s in scopes], values, order1, order2


# --------------------------------------------------------------------------- variable elimination


@settings(max_examples=150, deadline=None)
@given(factor_graphs())
def test_variable_elimination_equals_brute_force(graph):
    n, scopes, values, order1, order2 = graph
    exact = brute_force(n, scopes, values)
    plan1, plan2 = VEPlan(n, scopes, order1), VEPlan(n, scopes, order2)
    best1, actions1 = plan1.maximize(values)
    best2, _ = plan2.maximize(values)
    assert best1 == pytest.approx(exact.max(), abs=1e-9)
    assert best2 == pytest.approx(best1, abs=1e-9)  # the order does not change the value
    assert plan1.value(values, actions1) == pytest.approx(exact.max(), abs=1e-9)
    _, random_ties = plan1.maximize(values, np.random.default_rng(1), lowest_ties=False)
    assert plan1.value(values, random_ties) == pytest.approx(exact.max(), abs=1e-9)
    for tau in (1.0, 0.01):
        lz = logsumexp(exact / tau)
        assert plan1.log_partition(values, tau) == pytest.approx(lz, rel=1e-9, abs=1e-9)
        assert plan2.log_partition(values, tau) == pytest.approx(lz, rel=1e-9, abs=1e-9)
    default = VEPlan(n, scopes)
    assert default.order == min_degree_order(n, scopes)
    assert default.maximize(values)[0] == pytest.approx(exact.max(), abs=1e-9)


def test_chain_elimination_keeps_scopes_small():
    plan = VEPlan(6, [(i, i + 1) for i in range(5)])
    assert plan.order == (0, 1, 2, 3, 4, 5)
    assert plan.largest_scope == 1
    star = VEPlan(4, [(0, 1), (0, 2), (0, 3)], order=(0, 1, 2, 3))  # the hub first
    assert star.largest_scope == 3  # elimination creates a factor over three variables


def test_variable_elimination_samples_the_boltzmann_distribution():
    scopes = [(0, 1), (1, 2), (2,)]
    rng = np.random.default_rng(3)
    values = rng.normal(0, 1, 25 + 25 + 5)
    plan = VEPlan(3, scopes, order=(2, 0, 1))
    exact = brute_force(3, scopes, values)
    p = np.exp(exact - logsumexp(exact))
    counts = np.zeros(N_ACTIONS**3)
    draws = 20_000
    for _ in range(draws):
        a = plan.sample(values, 1.0, rng)
        counts[a[0] + 5 * a[1] + 25 * a[2]] += 1
    assert 0.5 * np.abs(counts / draws - p).sum() < 0.03


def test_plan_rejects_bad_graphs():
    with pytest.raises(ValueError, match="scopes"):
        VEPlan(2, [(0, 0)])
    with pytest.raises(ValueError, match="order"):
        VEPlan(2, [(0, 1)], order=(0, 0))
    with pytest.raises(ConfigError, match="coordination_edges"):
        CoordinatedRLearner(TWO_ROBOTS, LearnerConfig(learner="coordinated-rl"), edges=[(0, 2)])


# --------------------------------------------------------------------------- the learners


def test_registered():
    assert set(NAMES) == set(registry.names_of("joint"))
    for name in NAMES:
        learner = make_learner(RunConfig.from_overrides({"learner": name}))
        assert type(learner) is registry.get(name).load()
        assert name == learner.NAME and learner.POLICIES == ("joint",)


@pytest.mark.parametrize("exploration", ["softmax", "epsilon"])
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(
    ("task", "episodes"), [(ONE_ROBOT, 2000), (TWO_ROBOTS, 30_000)], ids=["1robot", "2robots"]
)
def test_learns_the_optimal_joint_policy(task, episodes, name, exploration):
    optimum = fewest_joint_steps(task)
    cfg = LearnerConfig(learner=name, episodes=episodes, exploration=exploration)
    learner = registry.get(name).load()(task, cfg)
    learner.train(0, episodes, np.random.default_rng(0))
    ret, outcome, steps = learner.evaluate("joint", 20, np.random.default_rng(0))
    assert outcome == GOAL
    assert steps == optimum
    gamma_n = cfg.gamma**task.n_robots
    assert ret == pytest.approx(gamma_n ** (steps - 1) * task.goal_reward)
    assert learner.first_train_goal >= 1
    assert learner.train_goals > 0
    assert learner.local_moves % task.n_robots == 0
    assert 2 <= learner.tip_cells <= (2 * task.half_width + 1) ** 2


def test_optimum_by_search():
    assert fewest_joint_steps(ONE_ROBOT) == 2
    assert fewest_joint_steps(TWO_ROBOTS) == 4


def test_coordinated_rl_on_one_robot_is_team_ql():
    """N = 1: one unary factor; the VE Soft-Max draw and the update equal Team-QL's exactly."""
    cfg = LearnerConfig(learner="team-ql", episodes=500)
    team = TeamQLearner(ONE_ROBOT, cfg)
    crl = CoordinatedRLearner(ONE_ROBOT, LearnerConfig(learner="coordinated-rl", episodes=500))
    team.train(0, 500, np.random.default_rng(5))
    crl.train(0, 500, np.random.default_rng(5))
    a, b = team.state_arrays(), crl.state_arrays()
    np.testing.assert_array_equal(a["owner0.keys"], b["owner0.keys"])
    np.testing.assert_allclose(a["owner0.q"], b["owner0.q"], rtol=0, atol=1e-12)


def test_distributed_ql_values_never_decrease():
    cfg = LearnerConfig(learner="distributed-ql", episodes=6000)
    learner = DistributedQLearner(TWO_ROBOTS, cfg)
    rng = np.random.default_rng(2)
    before = None
    for stop in range(200, 6001, 200):
        learner.train(stop - 200, stop, rng)
        t = learner.table
        now = [t["q"][i, : t.size[i]].copy() for i in range(t.owners)]
        if before is not None:
            for old, new in zip(before, now, strict=True):
                assert (new[: len(old)] >= old).all()  # rows keep their place; new rows append
        before = now
    assert max(q.max() for q in before) > 0  # it did learn something
    assert min(q.min() for q in before) == 0.0  # failures (−1) never lower a value below 0


CLIMBING = np.array([[11.0, -30.0, 0.0], [-30.0, 7.0, 6.0], [0.0, 0.0, 5.0]])


def play_climbing_game(update, trials=3000, seed=0):
    """Two learners on the climbing game (Claus & Boutilier 1998), uniform exploration."""
    rng = np.random.default_rng(seed)
    q = np.zeros((2, 1, 3))
    pi = np.full((2, 1), -1, dtype=np.int8)
    for _ in range(trials):
        a = rng.integers(0, 3, 2)
        r = CLIMBING[a[0], a[1]]
        for i in range(2):
            update(q, pi, i, a[i], r)
    return q, pi


def test_distributed_ql_solves_the_climbing_game_where_independent_ql_does_not():
    q, pi = play_climbing_game(lambda q, pi, i, a, r: dql_update(q, pi, i, 0, a, r))
    np.testing.assert_array_equal(q[0, 0], CLIMBING.max(axis=1))  # Q_1(a) = max_b R(a, b)
    np.testing.assert_array_equal(q[1, 0], CLIMBING.max(axis=0))
    assert tuple(pi[:, 0]) == (0, 0)  # the optimal joint action, payoff 11
    alpha = 0.1
    q_il, _ = play_climbing_game(
        lambda q, pi, i, a, r: hysteretic_update(q, i, 0, a, r, alpha, alpha)  # β = α: plain IL
    )
    greedy_il = (int(q_il[0, 0].argmax()), int(q_il[1, 0].argmax()))
    assert greedy_il != (0, 0)
    assert CLIMBING[greedy_il] < 11
    q_h, _ = play_climbing_game(
        lambda q, pi, i, a, r: hysteretic_update(q, i, 0, a, r, alpha, alpha / 10)
    )
    assert (int(q_h[0, 0].argmax()), int(q_h[1, 0].argmax())) == (0, 0)


def test_dql_policy_changes_only_on_strict_improvement():
    q = np.zeros((1, 1, 5))
    pi = np.full((1, 1), -1, dtype=np.int8)
    assert not dql_update(q, pi, 0, 0, 2, -1.0)  # a failure is never applied
    assert pi[0, 0] == -1
    assert dql_update(q, pi, 0, 0, 2, 3.0)
    assert pi[0, 0] == 2
    assert dql_update(q, pi, 0, 0, 4, 3.0)  # Q_i(s, 4) rises to the max, which stays 3
    assert pi[0, 0] == 2  # so π keeps its action
    assert not dql_update(q, pi, 0, 0, 4, 3.0)  # equal, not higher: nothing changes
    assert dql_update(q, pi, 0, 0, 1, 2.0)  # Q_i(s, 1) rises, the max does not
    assert pi[0, 0] == 2
    assert dql_update(q, pi, 0, 0, 1, 5.0)
    assert pi[0, 0] == 1


@pytest.mark.parametrize("name", NAMES)
def test_protocol_trains_and_evaluates_joint(name):
    config = RunConfig.from_overrides(
        {**TWO_ROBOT_FIELDS, "learner": name, "episodes": 1500, "eval_every": 500}
    )
    result = train(config, seed=0, progress=False)
    assert [e.episode for e in result.evaluations] == [500, 1000, 1500]
    assert {e.policy for e in result.evaluations} == {"joint"}
    assert all(e.cycles == e.length for e in result.evaluations)
    assert [ep for ep, _ in result.tip_cells] == [500, 1000, 1500]
    assert result.local_moves == result.learner.local_moves > 0
    assert result.learner.visited_states() > 0
    assert result.learner.nbytes() > 0


@pytest.mark.parametrize("exploration", ["softmax", "epsilon"])
@pytest.mark.parametrize("name", NAMES)
def test_save_load_continues_identically(name, exploration):
    task = TWO_ROBOTS.replace(slip=0.1)  # the slip draws must line up too
    cfg = LearnerConfig(learner=name, episodes=3000, exploration=exploration)
    cls = registry.get(name).load()
    straight = cls(task, cfg)
    straight.train(0, 3000, np.random.default_rng(7))
    first = cls(task, cfg)
    rng = np.random.default_rng(7)
    first.train(0, 1000, rng)
    saved = {k: np.array(v, copy=True) for k, v in first.state_arrays().items()}
    rng_state = rng.bit_generator.state
    second = cls(task, cfg)
    second.load_state_arrays(saved)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    first.train(1000, 3000, rng)
    second.train(1000, 3000, rng2)
    a, b, c = first.state_arrays(), second.state_arrays(), straight.state_arrays()
    assert a.keys() == b.keys() == c.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        np.testing.assert_array_equal(a[key], c[key], err_msg=key)
    with pytest.raises(ValueError, match="format_version"):
        cls(task, cfg).load_state_arrays({**saved, "format_version": np.array(99)})


def test_baselines_refuse_vetoes_and_bad_beta():
    with pytest.raises(ConfigError, match="vetoes"):
        TeamQLearner(TWO_ROBOTS, LearnerConfig(learner="team-ql", vetoes=True))
    learner = registry.get("hysteretic-ql").load()(
        TWO_ROBOTS, LearnerConfig(learner="hysteretic-ql", alpha=0.2)
    )
    assert learner.params.beta == pytest.approx(0.02)
    with pytest.raises(ValueError, match="policy"):
        learner.evaluate("round_robin", 10, np.random.default_rng(0))


def test_coordinated_rl_general_graph_and_memory():
    task = HoseTask(
        half_width=3, start=[(1, 0), (2, 0), (3, 0)], goal=(0, 2), max_segment=2.0, max_cycles=10
    )
    cfg = LearnerConfig(learner="coordinated-rl", episodes=300)
    chain = CoordinatedRLearner(task, cfg)
    assert chain.scopes == ((0, 1), (1, 2))
    triangle = CoordinatedRLearner(task, cfg, edges=[(0, 1), (1, 2), (0, 2)])
    lonely = CoordinatedRLearner(task, cfg, edges=[(0, 2)])
    assert lonely.scopes == ((0, 2), (1,))  # robot 1 in no edge gets a unary factor
    for learner in (chain, triangle, lonely):
        learner.train(0, 300, np.random.default_rng(0))
        _, outcome, steps = learner.evaluate("joint", 10, np.random.default_rng(0))
        assert 1 <= steps <= 10
    assert chain.row_bytes() == 2 * 25 * 8
    assert TeamQLearner(task, LearnerConfig(learner="team-ql")).row_bytes() == 125 * 8
    assert DistributedQLearner(task, LearnerConfig(learner="distributed-ql")).row_bytes() == 3 * 41

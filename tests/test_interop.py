"""The environments with unmodified third-party MARL clients: PettingZoo's conversions and render
test, SuperSuit's wrappers and vector envs, Stable-Baselines3 and Tianshou.

The optional packages come with the ``interop`` extra (``pip install -e '.[interop]'``); a test
skips when its package is missing. The README's "Use with other libraries" snippets are
:data:`SB3_SNIPPET` and :data:`TIANSHOU_SNIPPET`, run here as they are.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, render_test
from pettingzoo.utils.conversions import aec_to_parallel, parallel_to_aec
from pettingzoo.utils.wrappers import BaseWrapper

from drrql import HoseTask
from drrql.envs import geds_hose_v0, hose_v0

BOX = {"observation": "box"}
#: The tip one step below the goal; robot_1 moving up collides with robot_2.
GOAL_MAP = """
..G..
..2..
..1..
..S..
.....
"""

# The clients' checkers warn about style, SuperSuit and Tianshou about their own deprecations.
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

SB3_SNIPPET = """\
import supersuit as ss
from stable_baselines3 import PPO

from drrql.envs import hose_v0

# the joint-move game, one flat float32 Box observation per robot
env = hose_v0.parallel_env(observation="box", max_cycles=100)
env = ss.normalize_obs_v0(env)  # the Box's bounds -> [0, 1]
env = ss.pettingzoo_env_to_vec_env_v1(env)  # one SB3 environment per robot, one shared policy
env = ss.concat_vec_envs_v1(env, 2, num_cpus=0, base_class="stable_baselines3")
# no seed= here: SuperSuit 3.11's vector env has no seed() for SB3 to call
model = PPO("MlpPolicy", env, n_steps=256, batch_size=256, n_epochs=2, verbose=0)
model.learn(total_timesteps=4096)
actions, _ = model.predict(env.reset(), deterministic=True)
"""

TIANSHOU_SNIPPET = """\
from tianshou.algorithm.multiagent.marl import MultiAgentOffPolicyAlgorithm
from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv, PettingZooEnv

from drrql.envs import hose_v0


def make_env():
    # the round-robin game; observation="masked" hands Tianshou the legal-action mask
    return PettingZooEnv(hose_v0.env(observation="masked"))


envs = DummyVectorEnv([make_env, make_env])
robots = make_env()
policies = [MARLRandomDiscreteMaskedOffPolicyAlgorithm(robots.action_space) for _ in robots.agents]
algorithm = MultiAgentOffPolicyAlgorithm(algorithms=policies, env=robots)
collector = Collector(algorithm, envs, VectorReplayBuffer(10_000, len(envs)))
collector.reset()
stats = collector.collect(n_step=2000)
print(stats.n_collected_episodes, "episodes,", stats.n_collected_steps, "local moves")
"""


def _run(snippet: str, name: str) -> dict:
    namespace: dict = {"__name__": f"readme_{name}"}
    exec(compile(snippet, f"<README: {name}>", "exec"), namespace)
    return namespace


# --------------------------------------------------------------------------- PettingZoo conversions


def test_aec_to_parallel_refuses_the_round_robin_envs() -> None:
    """Why ``is_parallelizable`` is False: most episodes end inside a cycle, where
    aec_to_parallel steps a robot that is already done with a live action."""
    e = hose_v0.env()
    n = len(e.possible_agents)
    inside = 0
    for episode in range(200):
        e.reset(seed=episode)
        for space in e.action_spaces.values():
            space.seed(episode)
        moves = 0
        while not (any(e.terminations.values()) or any(e.truncations.values())):
            e.step(e.action_space(e.agent_selection).sample())
            moves += 1
        inside += moves % n != 0
    assert inside >= 180  # 196 with this seeding (the module doc of hose_v0 cites it)
    # forced to True, aec_to_parallel fails in those episodes, as first reported
    forced = hose_v0.env()
    forced.metadata = {**forced.metadata, "is_parallelizable": True}
    converted = aec_to_parallel(forced)
    rng = np.random.default_rng(0)
    failed = 0
    for episode in range(200):
        converted.reset(seed=episode)
        try:
            while converted.agents:
                converted.step({a: int(rng.integers(5)) for a in converted.agents})
        except ValueError as err:
            assert "only valid action is None" in str(err)
            failed += 1
    assert failed >= 150
    for aec in (hose_v0.env(), geds_hose_v0.env(n_control=16)):
        assert aec.metadata["is_parallelizable"] is False
        with pytest.raises(AssertionError, match="is_parallelizable"):
            aec_to_parallel(aec)


@pytest.mark.parametrize("observation", ["dict", "box"])
def test_aec_to_parallel_over_200_random_episodes(observation: str) -> None:
    """aec_to_parallel over the AEC view of the native parallel env (the route SuperSuit's AEC
    wrappers take on a parallel env) plays exactly like the native env, 200 random episodes."""
    wrapped = aec_to_parallel(
        BaseWrapper(parallel_to_aec(hose_v0.parallel_env(slip=0.2, observation=observation)))
    )
    assert type(wrapped).__name__ == "aec_to_parallel_wrapper"
    native = hose_v0.parallel_env(slip=0.2, observation=observation)
    rng = np.random.default_rng(0)
    outcomes = set()
    for episode in range(200):
        assert data_equivalence(wrapped.reset(seed=episode), native.reset(seed=episode))
        while native.agents:
            actions = {agent: int(rng.integers(5)) for agent in native.agents}
            got, want = wrapped.step(actions), native.step(actions)
            assert data_equivalence(tuple(dict(part) for part in got), want)
            outcomes.add(want[4]["robot_1"]["outcome"])
        assert wrapped.agents == []
    assert {"ok", "collision", "overstretch"} <= outcomes


# --------------------------------------------------------------------------- PettingZoo's render test


def test_render_test() -> None:
    render_test(hose_v0.env)
    render_test(lambda render_mode=None: geds_hose_v0.env(n_control=16, render_mode=render_mode))


# --------------------------------------------------------------------------- SuperSuit's wrappers


def _wrappers() -> dict:
    ss = pytest.importorskip("supersuit")
    return {
        "flatten_v0": ss.flatten_v0,
        "dtype_v0": lambda e: ss.dtype_v0(e, np.float64),
        "normalize_obs_v0": ss.normalize_obs_v0,
        "pad_observations_v0": ss.pad_observations_v0,
        "frame_stack_v1": lambda e: ss.frame_stack_v1(e, 3),
        # SuperSuit 3.11 bounds the indicator by min(high) but writes max(high) (its PR #240):
        # exact only on equal bounds, so after normalize_obs_v0 (the module doc of hose_v0 says so)
        "agent_indicator_v0": lambda e: ss.agent_indicator_v0(ss.normalize_obs_v0(e)),
        "black_death_v3": ss.black_death_v3,
    }


WRAPPERS = [
    "flatten_v0",
    "dtype_v0",
    "normalize_obs_v0",
    "pad_observations_v0",
    "frame_stack_v1",
    "agent_indicator_v0",
    "black_death_v3",
]


def _play_parallel(env, episodes: int, seed: int) -> int:
    """Random episodes; every observation must lie in its space. Returns the steps played."""
    rng = np.random.default_rng(seed)
    steps = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        while env.agents:
            for agent, o in obs.items():
                assert env.observation_space(agent).contains(o), (agent, o)
            obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
            steps += 1
    return steps


@pytest.mark.parametrize("name", WRAPPERS)
def test_supersuit_wrapper_on_the_parallel_box(name: str) -> None:
    wrap = _wrappers()[name]
    parallel_api_test(wrap(hose_v0.parallel_env(observation="box", slip=0.2)), num_cycles=200)
    env = wrap(hose_v0.parallel_env(observation="box", slip=0.2))
    assert _play_parallel(env, 100, 3) > 100


@pytest.mark.parametrize("name", WRAPPERS)
def test_supersuit_wrapper_on_the_aec_box(name: str) -> None:
    wrap = _wrappers()[name]
    if name == "black_death_v3":  # a parallel-only wrapper: SuperSuit converts with aec_to_parallel
        with pytest.raises(AssertionError, match="is_parallelizable"):
            wrap(hose_v0.env(observation="box"))
        return
    api_test(wrap(hose_v0.env(observation="box", slip=0.2)), num_cycles=300)
    env = wrap(hose_v0.env(observation="box", slip=0.2))
    rng = np.random.default_rng(5)
    moves = 0
    for episode in range(100):
        env.reset(seed=episode)
        for agent in env.agent_iter():
            obs, _, terminated, truncated, _ = env.last()
            assert env.observation_space(agent).contains(obs), (agent, obs)
            env.step(None if terminated or truncated else int(rng.integers(5)))
            moves += 1
    assert moves > 500


def test_supersuit_wrappers_change_what_they_say() -> None:
    ss = pytest.importorskip("supersuit")
    raw = hose_v0.parallel_env(observation="box")
    space = raw.observation_space("robot_1")
    obs_raw, _ = raw.reset()
    normalized = ss.normalize_obs_v0(hose_v0.parallel_env(observation="box"))
    obs, _ = normalized.reset()
    want = (obs_raw["robot_2"] - space.low) / (space.high - space.low)
    np.testing.assert_allclose(obs["robot_2"], want, rtol=1e-6)
    indicated = ss.agent_indicator_v0(hose_v0.parallel_env(observation="box"))
    obs, _ = indicated.reset()  # the indicator is appended (its value is SuperSuit's max(high))
    np.testing.assert_array_equal(obs["robot_3"][: space.shape[0]], obs_raw["robot_3"])
    assert np.flatnonzero(obs["robot_3"][space.shape[0] :]).tolist() == [2]
    stacked = ss.frame_stack_v1(hose_v0.parallel_env(observation="box"), 3)
    obs, _ = stacked.reset()
    assert obs["robot_1"].shape == (3 * space.shape[0],)
    # black_death: the robots all end together; SuperSuit 3.11 reports the end one step late
    # (its issue #254), with zero observations, and the env takes that extra step
    dead = ss.black_death_v3(hose_v0.parallel_env(task=HoseTask.from_map(GOAL_MAP), **BOX))
    dead.reset()
    obs, rewards, dones, _, _ = dead.step({"robot_1": 0, "robot_2": 4})  # up into robot_2
    assert rewards == {"robot_1": -1.0, "robot_2": -1.0}
    steps = 1
    while dead.agents:
        obs, rewards, dones, _, _ = dead.step({a: 0 for a in dead.agents})
        steps += 1
        assert not any(o.any() for o in obs.values()) and set(rewards.values()) == {0.0}
    assert steps <= 2 and all(dones.values())


def test_supersuit_on_the_geds_box() -> None:
    ss = pytest.importorskip("supersuit")

    def chain(e):
        return ss.frame_stack_v1(ss.agent_indicator_v0(ss.normalize_obs_v0(e)), 2)

    api_test(chain(geds_hose_v0.env(n_control=16, observation="box")), num_cycles=12)
    parallel = chain(geds_hose_v0.parallel_env(n_control=16, observation="box"))
    parallel_api_test(parallel, num_cycles=6)
    assert _play_parallel(ss.black_death_v3(parallel), 3, 0) >= 3


def test_supersuit_vector_env() -> None:
    ss = pytest.importorskip("supersuit")
    vec = ss.pettingzoo_env_to_vec_env_v1(hose_v0.parallel_env(observation="box", slip=0.1))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0)  # a gymnasium vector env of 2 × 4 robots
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (8, 14) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    done = 0
    for _ in range(500):
        obs, rewards, terminations, truncations, infos = vec.step(rng.integers(0, 5, 8))
        assert obs.shape == (8, 14) and rewards.shape == (8,)
        done += int(np.sum(terminations | truncations))
    assert done > 0
    vec.close()


# --------------------------------------------------------------------------- Tianshou


def _collected(collector, key: str) -> np.ndarray:
    """``info[key]`` of every transition in the collector's buffer."""
    buffer = collector.buffer
    return np.asarray(buffer.info[key][buffer.sample_indices(0)])


def _collected_outcomes(collector) -> set:
    return set(_collected(collector, "outcome").tolist())


@pytest.mark.slow  # the import, and 2,000 local moves
def test_tianshou_readme_snippet() -> None:
    pytest.importorskip("tianshou")
    ns = _run(TIANSHOU_SNIPPET, "tianshou")
    stats = ns["stats"]
    assert stats.n_collected_steps == 2000 and stats.n_collected_episodes > 20
    outcomes = _collected_outcomes(ns["collector"])
    # the mask reached Tianshou: a masked round-robin move never collides or crosses
    assert "ok" in outcomes and not outcomes & {"collision", "hose_crossing"}
    violations = _collected(ns["collector"], "violations")
    assert violations.shape == (2000, 4) and violations.dtype == np.bool_
    violated = ~np.isin(_collected(ns["collector"], "outcome"), ["ok", "goal"])
    np.testing.assert_array_equal(violations.any(axis=1), violated)
    assert violated.any()


@pytest.mark.slow  # importing Tianshou (torch, tensorboard, pandas) alone takes 5–12 s here
@pytest.mark.parametrize(
    "make",
    [
        lambda: hose_v0.env(),  # the Dict observation (the collector once failed on infos)
        lambda: hose_v0.env(observation="box", slip=0.2),
        lambda: geds_hose_v0.env(n_control=16, observation="masked"),
    ],
    ids=["dict", "box", "geds-masked"],
)
def test_tianshou_collector(make) -> None:
    pytest.importorskip("tianshou")
    from tianshou.algorithm.multiagent.marl import MultiAgentOffPolicyAlgorithm
    from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    envs = DummyVectorEnv([lambda: PettingZooEnv(make()), lambda: PettingZooEnv(make())])
    probe = PettingZooEnv(make())
    policies = [
        MARLRandomDiscreteMaskedOffPolicyAlgorithm(probe.action_space) for _ in probe.agents
    ]
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=policies, env=probe)
    collector = Collector(algorithm, envs, VectorReplayBuffer(2000, 2))
    collector.reset()
    stats = collector.collect(n_step=400)
    assert stats.n_collected_steps == 400
    assert "ok" in _collected_outcomes(collector)


# --------------------------------------------------------------------------- Stable-Baselines3


@pytest.mark.slow  # importing torch and SB3, then 4,096 PPO steps: about 10 s
def test_sb3_readme_snippet() -> None:
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    ns = _run(SB3_SNIPPET, "sb3")
    assert ns["model"].num_timesteps >= 4096
    assert ns["actions"].shape == (8,) and set(ns["actions"].tolist()) <= set(range(5))
    ns["env"].close()

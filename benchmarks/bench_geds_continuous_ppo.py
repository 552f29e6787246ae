"""A standard library learning on the continuous-action GEDS hose: SB3 PPO through SuperSuit, CPU.

The concurrent game :func:`drrql.envs.geds_hose_continuous_v0.parallel_env` (the paper's task:
4 robots, 19 × 19 cells, goal (−2, −2); every robot commands a displacement of at most one cell
per joint step; episodes of at most ``--max-cycles`` joint steps) with SuperSuit's observation
normalization and vector env (one SB3 environment per robot, one shared policy; the robot's
one-hot index is in its observation) and Stable-Baselines3's PPO (MlpPolicy, defaults but the
rollout size), trained for ``--minutes`` of wall time. Every ``--eval-every`` timesteps the
deterministic policy plays ``--eval-episodes`` episodes; recorded: the return (sparse part and
shaping), the final tip–goal distance, the outcome. A uniformly random policy and the policy that
never moves are measured the same way for reference. Writes ``--out`` (JSON) and ``--plot`` (PNG).

``python benchmarks/bench_geds_continuous_ppo.py --minutes 6 --out docs/benchmarks/geds_continuous_ppo.json
--plot docs/figures/geds_continuous_ppo.png``
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

warnings.filterwarnings("ignore")


def make_env(args, normalize: bool = True):
    import supersuit as ss

    from drrql.envs import geds_hose_continuous_v0

    env = geds_hose_continuous_v0.parallel_env(reward=args.reward, max_cycles=args.max_cycles)
    return ss.normalize_obs_v0(env) if normalize else env


def play(env, policy, episodes: int, seed: int) -> dict:
    """Episodes of ``policy(agent, obs) -> action`` on a parallel env: returns, outcomes,
    final tip distances."""
    rets, outcomes, dists, lengths = [], {}, [], []
    for k in range(episodes):
        obs, infos = env.reset(seed=seed + k)
        ret, steps, info = 0.0, 0, infos["robot_1"]
        while env.agents:
            actions = {a: policy(a, obs[a]) for a in env.agents}
            obs, rewards, _, _, infos = env.step(actions)
            ret += rewards["robot_1"]
            steps += 1
            info = infos["robot_1"]
        rets.append(ret)
        lengths.append(steps)
        dists.append(info["tip_distance"])
        outcomes[info["outcome"]] = outcomes.get(info["outcome"], 0) + 1
    return {
        "return_mean": float(np.mean(rets)),
        "tip_distance_mean": float(np.mean(dists)),
        "tip_distance_min": float(np.min(dists)),
        "length_mean": float(np.mean(lengths)),
        "outcomes": outcomes,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=6.0)
    ap.add_argument("--reward", choices=("shaped", "sparse"), default="shaped")
    ap.add_argument("--max-cycles", type=int, default=60)
    ap.add_argument("--eval-every", type=int, default=20_000, help="timesteps (all robots)")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/benchmarks/geds_continuous_ppo.json"))
    ap.add_argument("--plot", type=Path, default=Path("docs/figures/geds_continuous_ppo.png"))
    a = ap.parse_args()

    import supersuit as ss
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    vec = ss.pettingzoo_env_to_vec_env_v1(make_env(a))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    vec = VecMonitor(vec)
    # no seed= to PPO: SuperSuit 3.11's vector env has no seed() for SB3 to call
    model = PPO("MlpPolicy", vec, n_steps=512, batch_size=512, verbose=0, device="cpu")
    evaluation = make_env(a)
    rng = np.random.default_rng(a.seed)
    space = evaluation.action_space("robot_1")
    reference = {
        "random": play(evaluation, lambda ag, o: rng.uniform(-1, 1, 2), a.eval_episodes, 10_000),
        "never moves": play(evaluation, lambda ag, o: np.zeros(2), 1, 10_000),
    }
    assert space.shape == (2,)
    curve: list[dict] = []
    started = time.perf_counter()

    def evaluate(steps: int) -> None:
        got = play(evaluation, lambda ag, o: model.predict(o, deterministic=True)[0],
                   a.eval_episodes, 20_000)  # fmt: skip
        monitor = [e["r"] for e in model.ep_info_buffer] if model.ep_info_buffer else []
        curve.append({"timesteps": steps, "seconds": time.perf_counter() - started, **got,
                      "train_episode_return_mean": float(np.mean(monitor)) if monitor else None})  # fmt: skip
        print(json.dumps(curve[-1]), flush=True)

    class Budget(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_eval = 0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                evaluate(self.num_timesteps)
                self.next_eval += a.eval_every
            return time.perf_counter() - started < 60 * a.minutes

    model.learn(total_timesteps=10**9, callback=Budget())
    evaluate(model.num_timesteps)
    data = {
        "library": "stable-baselines3 PPO (MlpPolicy) via SuperSuit pettingzoo_env_to_vec_env_v1",
        "env": "drrql.envs.geds_hose_continuous_v0.parallel_env",
        "reward": a.reward,
        "max_cycles": a.max_cycles,
        "minutes": a.minutes,
        "timesteps": int(model.num_timesteps),
        "timesteps_per_second": model.num_timesteps / (time.perf_counter() - started),
        "reference": reference,
        "curve": curve,
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    plot(data, a.plot)


def plot(data: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    curve = data["curve"]
    steps = [c["timesteps"] / 1e3 for c in curve]
    fig = Figure(figsize=(9, 3.4), dpi=110)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    ax1.plot(steps, [c["return_mean"] for c in curve], "o-", ms=3, label="PPO, deterministic")
    train = [(s, c["train_episode_return_mean"]) for s, c in zip(steps, curve, strict=True)
             if c["train_episode_return_mean"] is not None]  # fmt: skip
    if train:
        ax1.plot(*zip(*train, strict=True), "-", color="0.6", label="PPO, training episodes")
    for name, style in (("random", ":"), ("never moves", "--")):
        ax1.axhline(data["reference"][name]["return_mean"], ls=style, color="k", lw=1, label=name)
    ax1.set_xlabel("timesteps (thousands; one per robot per joint step)")
    ax1.set_ylabel(f"episode return ({data['reward']})")
    ax1.legend(fontsize=7)
    ax2.plot(steps, [c["tip_distance_mean"] for c in curve], "o-", ms=3, label="PPO, final")
    ax2.axhline(data["reference"]["never moves"]["tip_distance_mean"], ls="--", color="k", lw=1,
                label="start (never moves)")  # fmt: skip
    ax2.axhline(0.5, color="tab:green", lw=1, label="goal radius")
    ax2.set_xlabel("timesteps (thousands)")
    ax2.set_ylabel("tip–goal distance at the end (cells)")
    ax2.legend(fontsize=7)
    fig.suptitle(f"SB3 PPO on drrql_geds_hose_continuous_v0, {data['minutes']:.0f} min CPU",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


if __name__ == "__main__":
    main()

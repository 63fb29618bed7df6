"""Learning is real: TD3 on the reward-history state improves a toy task's reward over training.

The toy keeps what matters of the real task for the ``rewards15`` state: the policy sees only its
last 15 rewards (the same ``RewardHistory`` wrapper), the reward is a probability-like score that
grows as the "hand" nears the "cube", and the start is fixed. It runs in seconds, so the check
that a reward-state policy learns at all does not need hours of simulation.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from pepperlift.rl.evaluation import evaluate, summarize
from pepperlift.rl.training import _sb3_arguments
from pepperlift.rl.representations import RewardHistory


class ToyReach(gym.Env):
    """A point on [-1, 1] that starts at 0.8 (+- 0.05) and must reach 0; reward = exp(-4 |x|)."""

    def __init__(self) -> None:
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = 0.0

    def _info(self) -> dict:
        reward = float(np.exp(-4.0 * abs(self.x)))
        return {"reward": reward, "predicted_success": reward, "ended_on_success": reward >= 0.9,
                "is_success": abs(self.x) < 0.05}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.8 + float(self.np_random.uniform(-0.05, 0.05))
        return np.array([self.x], np.float32), self._info()

    def step(self, action):
        self.x = float(np.clip(self.x + 0.15 * float(np.clip(action[0], -1, 1)), -1.0, 1.0))
        info = self._info()
        return np.array([self.x], np.float32), info["reward"], info["ended_on_success"], False, info


def _env() -> gym.Env:
    return RewardHistory(gym.wrappers.TimeLimit(ToyReach(), max_episode_steps=15), 15)


def test_td3_on_the_reward_history_learns_to_raise_the_reward():
    import torch
    from stable_baselines3 import TD3

    env = _env()
    # A small MLP and one torch thread: the toy needs no more, and two threads beside the other pytest
    # worker spin (SB3's default [400, 300] net and batch 256: 30 s alone, ≈ 100 s in `make test`; this: 8 s).
    model = TD3("MlpPolicy", env, seed=1, device="cpu", learning_starts=200, verbose=0, batch_size=64,
                policy_kwargs={"net_arch": [64, 64]}, **_sb3_arguments({"action_noise_sigma": 0.3}, env.action_space))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        before = summarize(evaluate(model, env, 1, 1000, min_episodes=5))
        model.learn(total_timesteps=1500)
        after = summarize(evaluate(model, env, 1, 1000, min_episodes=5))  # the same five episodes
    finally:
        torch.set_num_threads(threads)
    # Measured: GT success 0 -> 0.6, reward 0.62 -> 2.76 per episode (seed 1; seeds 0 and 2: from 1.25 and
    # 0.71 to the same 0.6 and 2.76).
    assert before["gt_success_rate"] == 0.0 and after["gt_success_rate"] >= 0.4, (before, after)
    assert after["avg_env_reward"] > 2 * before["avg_env_reward"], (before, after)

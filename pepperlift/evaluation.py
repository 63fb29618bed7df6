"""Testing trained policies and summarising them the way the paper's Table 1 does.

Every test episode is reset with its own seed (``seed + k``) and the policy acts
deterministically, so an evaluation is repeatable. Per policy we report:

* ``avg_reward``: mean episode return (sum of predicted rewards), the paper's "Avg. Reward";
* ``avg_task_success_pct``: 100 x the mean, over episodes, of the reward model's success
  probability at the episode's last step. This is our reading of the paper's
  "Avg. Task Success (%)": values such as 2.7e-5 % cannot be a fraction of a few hundred
  episodes, but are natural for a mean probability;
* ``predicted_success_rate``: fraction of episodes ended by the reward model (probability
  reached ``env.success_threshold``);
* ``gt_success_rate``: fraction of episodes in which the simulator's ground-truth predicate
  (cube held and lifted) held at some step;
* ``disagreement_rate``: fraction of episodes where the two success flags differ;
* ``mean_episode_length``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Episode:
    seed: int
    rewards: list[float] = field(default_factory=list)
    gt: list[bool] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    terminated: bool = False

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def gt_success(self) -> bool:
        return any(self.gt)


def run_episode(model, env, seed: int, keep_frames: bool = False) -> Episode:
    """One deterministic test episode from ``env.reset(seed=seed)``; frames are the reward camera's."""
    observation, info = env.reset(seed=seed)
    episode = Episode(seed)
    if keep_frames:
        episode.frames.append(env.unwrapped.camera_frame(*env.unwrapped.settings.env.reward_camera).copy())
    done = False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, info = env.step(action)
        episode.rewards.append(float(reward))
        episode.gt.append(bool(info["is_success"]))
        episode.terminated = bool(terminated)
        done = terminated or truncated
        if keep_frames:
            episode.frames.append(env.unwrapped.camera_frame(*env.unwrapped.settings.env.reward_camera).copy())
    return episode


def evaluate(model, env, timesteps: int, seed: int) -> list[Episode]:
    """Whole episodes (seeds ``seed``, ``seed + 1``, ...) until at least ``timesteps`` steps were taken."""
    episodes, steps = [], 0
    while steps < timesteps:
        episode = run_episode(model, env, seed + len(episodes))
        episodes.append(episode)
        steps += episode.length
    return episodes


def summarize(episodes: list[Episode]) -> dict:
    """The per-policy figures (see the module docstring); all finite."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    predicted = np.array([e.terminated for e in episodes])
    gt = np.array([e.gt_success for e in episodes])
    return {
        "episodes": len(episodes),
        "timesteps": int(sum(e.length for e in episodes)),
        "avg_reward": round(float(np.mean([sum(e.rewards) for e in episodes])), 6),
        "avg_task_success_pct": round(float(100 * np.mean([e.rewards[-1] for e in episodes])), 6),
        "predicted_success_rate": round(float(predicted.mean()), 6),
        "gt_success_rate": round(float(gt.mean()), 6),
        "disagreement_rate": round(float((predicted != gt).mean()), 6),
        "mean_episode_length": round(float(np.mean([e.length for e in episodes])), 3),
    }


def episodes_csv(episodes: list[Episode]) -> bytes:
    rows = ["episode,seed,reward,final_predicted,length,predicted_success,gt_success"] + [
        f"{i},{e.seed},{sum(e.rewards):.6f},{e.rewards[-1]:.6f},{e.length},{int(e.terminated)},{int(e.gt_success)}"
        for i, e in enumerate(episodes)]
    return ("\n".join(rows) + "\n").encode()

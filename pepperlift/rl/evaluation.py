"""Testing trained policies and summarising them the way the paper's Table 1 does.

Every test episode is reset with its own seed (``seed + k``) and the policy acts
deterministically, so an evaluation is repeatable. Per policy we report:

* ``avg_reward``: mean episode sum of the reward model's success probabilities, the paper's
  "Avg. Reward" (with ``env.reward_temperature`` != 1 the policy was trained on softened
  rewards; their sum is ``avg_env_reward``);
* ``avg_task_success_pct``: 100 x the mean, over episodes, of the reward model's success
  probability at the episode's last step. This is our reading of the paper's
  "Avg. Task Success (%)": values such as 2.7e-5 % cannot be a fraction of a few hundred
  episodes, but are natural for a mean probability;
* ``predicted_success_rate``: fraction of episodes ended by the reward model (probability
  reached ``env.success_threshold``);
* ``gt_success_rate``: fraction of episodes in which the simulator's ground-truth predicate
  (cube held and lifted) held at some step, with its 95 % Wilson interval
  (``gt_success_ci95``);
* ``disagreement_rate``: fraction of episodes where the two success flags differ;
* ``mean_episode_length``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pepperlift.core.io import csv_bytes
from pepperlift.core.stats import paired_counts, wilson_interval


@dataclass
class Episode:
    seed: int
    rewards: list[float] = field(default_factory=list)
    predicted: list[float] = field(default_factory=list)
    gt: list[bool] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    ended_on_success: bool = False

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def gt_success(self) -> bool:
        return any(self.gt)


def run_episode(model, env, seed: int, keep_frames: bool = False) -> Episode:
    """One deterministic test episode from ``env.reset(seed=seed)``; frames are the reward camera's. A policy that
    keeps an episode's state (:class:`~pepperlift.rl.demonstrations.ScriptedDemonstrator`) is told each reset's seed
    through its ``start_episode``."""
    observation, info = env.reset(seed=seed)
    if hasattr(model, "start_episode"):
        model.start_episode(seed)
    episode = Episode(seed)
    if keep_frames:
        episode.frames.append(env.unwrapped.camera_frame(*env.unwrapped.settings.env.reward_camera).copy())
    done = False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, info = env.step(action)
        episode.rewards.append(float(reward))
        episode.predicted.append(float(info["predicted_success"]))
        episode.gt.append(bool(info["is_success"]))
        episode.ended_on_success = bool(info["ended_on_success"])
        done = terminated or truncated
        if keep_frames:
            episode.frames.append(env.unwrapped.camera_frame(*env.unwrapped.settings.env.reward_camera).copy())
    return episode


def evaluate(model, env, timesteps: int, seed: int, min_episodes: int = 1) -> list[Episode]:
    """Whole episodes (seeds ``seed``, ``seed + 1``, ...) until at least ``timesteps`` steps were
    taken and at least ``min_episodes`` episodes were played."""
    episodes, steps = [], 0
    while steps < timesteps or len(episodes) < min_episodes:
        episode = run_episode(model, env, seed + len(episodes))
        episodes.append(episode)
        steps += episode.length
    return episodes


def summarize(episodes: list[Episode]) -> dict:
    """The per-policy figures (see the module docstring); all finite."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    predicted = [e.ended_on_success for e in episodes]
    gt = [e.gt_success for e in episodes]
    rates = success_rates(predicted, gt)
    low, high = wilson_interval(sum(gt), len(episodes))
    return {
        "episodes": len(episodes),
        "timesteps": int(sum(e.length for e in episodes)),
        "avg_reward": mean([sum(e.predicted) for e in episodes]),
        "avg_env_reward": mean([sum(e.rewards) for e in episodes]),
        "avg_task_success_pct": mean([e.predicted[-1] for e in episodes], scale=100),
        "predicted_success_rate": rates["predicted_success_rate"],
        "gt_success_rate": rates["gt_success_rate"],
        "gt_success_ci95": [round(low, 6), round(high, 6)],
        "disagreement_rate": rates["disagreement_rate"],
        "mean_episode_length": mean([e.length for e in episodes], digits=3),
    }


def paired_gt(episodes: list[Episode], control: list[Episode]) -> dict:
    """GT success of a policy (``episodes``) against a control played on the very same test episodes (the same
    reset seeds, in the same order): :func:`~pepperlift.core.stats.paired_counts` of the two, with McNemar's p.
    Paired, it can tell two policies apart where their two Wilson intervals overlap."""
    if [e.seed for e in episodes] != [e.seed for e in control]:
        raise ValueError(f"paired episodes need the same reset seeds in the same order: {len(episodes)} episodes "
                         f"from seed {episodes[0].seed if episodes else None}, {len(control)} from "
                         f"{control[0].seed if control else None}")
    return paired_counts([e.gt_success for e in episodes], [e.gt_success for e in control])


def cell_figures(spec, train_timesteps: int, episodes: list[Episode]) -> dict:
    """One trained cell's test figures as metrics/eval files hold them: the cell (a
    :class:`~pepperlift.rl.spec.TrainSpec`: name, algorithm, representation, seed, protocol deviations), its
    training budget and :func:`summarize` of ``episodes``."""
    deviations = spec.deviations()
    return {"cell": spec.name, "algorithm": spec.algorithm, "representation": spec.representation,
            "seed": spec.seed, "train_timesteps": train_timesteps, "paper_protocol": not deviations,
            "deviations": deviations, **summarize(episodes)}


def mean(values, digits: int = 6, scale: float = 1) -> float:
    """``scale`` x the mean of ``values``, rounded; 0.0 for no values (a budget too short to end an episode)."""
    return round(float(scale * np.mean(values)), digits) if len(values) else 0.0


def success_rates(predicted, gt) -> dict[str, float]:
    """Per-episode success flags -> the fractions of episodes the reward model ended, that ground truth
    saw lifted, and where the two disagree (the statistics of training and of testing alike)."""
    predicted, gt = np.asarray(predicted, dtype=bool), np.asarray(gt, dtype=bool)
    return {"predicted_success_rate": mean(predicted), "gt_success_rate": mean(gt),
            "disagreement_rate": mean(predicted != gt)}


def episodes_csv(episodes: list[Episode]) -> bytes:
    """One row per test episode (``reports/eval/<cell>.csv``)."""
    return csv_bytes(["episode", "seed", "reward", "final_predicted", "length", "predicted_success", "gt_success"],
                     [[i, e.seed, f"{sum(e.predicted):.6f}", f"{e.predicted[-1]:.6f}", e.length,
                       int(e.ended_on_success), int(e.gt_success)] for i, e in enumerate(episodes)])

"""Training one cell of the grid (Stable-Baselines3 DDPG and TD3): envs, the episode log, the loop.

Hyperparameters are SB3's defaults unless a profile overrides them (``policy.hyperparameters``).
Two settings are ours and documented where they are set:

* the replay buffer is capped at ``replay_buffer_gb`` so image observations fit in memory
  (SB3's default of 10^6 transitions of 320x240 images would need 460 GB);
* with ``n_envs`` > 1 parallel environments, ``gradient_steps = -1`` (SB3: "as many gradient
  steps as environment steps in the rollout"), so each collected transition is followed by one
  update, exactly as with SB3's single-env default (``train_freq=1``, ``gradient_steps=1``).

Learners train on the CPU (``policy.device: cpu``) unless the profile asks for a GPU (``auto`` or ``cuda``,
:func:`torch_device`); policies are always loaded onto the CPU to be evaluated.

Demonstrations (:mod:`pepperlift.rl.demonstrations`; the learners' side in :mod:`pepperlift.rl.learners`) and
checkpoint selection (:mod:`pepperlift.rl.selection`) are levers a cell's spec turns on; :mod:`pepperlift.rl.storage`
saves the trained model.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from pepperlift.core.io import csv_bytes
from pepperlift.rl.learners import mixed_replay_buffer, with_behaviour_cloning
from pepperlift.rl.evaluation import Episode, evaluate, mean, success_rates
from pepperlift.rl.selection import CheckpointSelection
from pepperlift.rl.spec import SB3_DEFAULT_BUFFER, TrainSpec, algorithm_class, torch_device

#: The keys of :func:`train_policy`'s summary that are wall-clock figures: the training stages write them to
#: the cell's timing file (:func:`pepperlift.core.host.write_timing`), not to its result.
TIMING_KEYS = ("train_seconds", "seconds_per_step")


def buffer_size(observation_space, cap_gb: float, requested: int = SB3_DEFAULT_BUFFER) -> int:
    """Transitions that fit in ``cap_gb`` (observation and next observation stored per transition)."""
    per_transition = 2 * int(np.prod(observation_space.shape)) * observation_space.dtype.itemsize + 64
    return int(max(1, min(requested, cap_gb * 1e9 // per_transition)))


def build_env(settings, representation: str, resource: Path):
    """The registered env wrapped in one representation (module-level: picklable for subprocesses).

    Also limits NumPy's BLAS to one thread in the calling process. An env's NumPy work is small
    (pca50's projection: 1 ms), and OpenBLAS's idle worker threads spin-wait after each call,
    taking the cores from the other env process and the learner: DDPG on pca50 ran at 127 ms per
    step with OpenBLAS's default 2 threads and at 61 ms with 1. Torch's own threads are untouched.
    """
    from threadpoolctl import threadpool_limits

    from pepperlift.rl.env import make
    from pepperlift.rl.representations import wrap

    threadpool_limits(limits=1, user_api="blas")
    return wrap(make(settings), representation, resource)


def play(model, settings, representation: str, resource: Path, timesteps: int, seed: int,
         min_episodes: int) -> list[Episode]:
    """``model``'s deterministic episodes (:func:`~pepperlift.rl.evaluation.evaluate`: seeds ``seed``, ``seed + 1``,
    ...) in a fresh env of ``representation``, closed after: a cell's test episodes, a control's, a validation's."""
    env = build_env(settings, representation, resource)
    try:
        return evaluate(model, env, timesteps, seed, min_episodes)
    finally:
        env.close()


def make_vec_env(settings, representation: str, resource: Path, n_envs: int, seed: int):
    """``n_envs`` envs (in subprocesses when > 1), seeded ``seed, seed + 1, ...`` at their first reset."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factory = partial(build_env, settings, representation, Path(resource))
    vec = DummyVecEnv([factory]) if n_envs == 1 else SubprocVecEnv([factory] * n_envs, start_method="spawn")
    vec.seed(seed)
    return vec


class EpisodeLog:
    """Per-episode return, length, predicted and ground-truth success, from vec-env step results."""

    def __init__(self, n_envs: int, threshold: float) -> None:
        self.threshold = threshold
        self.episodes: list[dict] = []
        self._open = [self._blank() for _ in range(n_envs)]

    @staticmethod
    def _blank() -> dict:
        return {"reward": 0.0, "length": 0, "gt_success": False, "final_predicted": 0.0}

    def update(self, rewards, dones, infos, timesteps: int) -> list[dict]:
        """Add one vec-env step; return the episodes that ended in it."""
        ended = []
        for i, (reward, done, info) in enumerate(zip(rewards, dones, infos)):
            episode = self._open[i]
            episode["reward"] += float(reward)
            episode["length"] += 1
            episode["gt_success"] |= bool(info["is_success"])
            episode["final_predicted"] = float(info["predicted_success"])
            if done:
                episode.update(predicted_success=episode["final_predicted"] >= self.threshold,
                               timesteps=timesteps, episode=len(self.episodes))
                self.episodes.append(episode)
                ended.append(episode)
                self._open[i] = self._blank()
        return ended

    def csv(self) -> bytes:
        """The finished episodes, one CSV row each (``episodes.csv`` beside a saved policy)."""
        return csv_bytes(["episode", "timesteps", "reward", "length", "predicted_success", "gt_success"],
                         [[e["episode"], e["timesteps"], f"{e['reward']:.6f}", e["length"], int(e["predicted_success"]),
                           int(e["gt_success"])] for e in self.episodes])


def _callback(log: EpisodeLog, live, progress: Callable[[int, int], None] | None, offset: int = 0):
    """SB3 callback feeding ``log``; ``offset`` = environment steps taken before ``learn`` (demonstrations)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Log(BaseCallback):
        def _on_step(self) -> bool:
            for episode in log.update(self.locals["rewards"], self.locals["dones"], self.locals["infos"],
                                      offset + self.num_timesteps):
                if live is not None:
                    live.log_metric("timesteps", episode["timesteps"])
                    live.log_metric("train/episode_reward", round(episode["reward"], 6))
                    live.log_metric("train/episode_length", episode["length"])
                    live.log_metric("train/predicted_success", int(episode["predicted_success"]))
                    live.log_metric("train/gt_success", int(episode["gt_success"]))
                    live.next_step()
                if progress is not None and len(log.episodes) % 20 == 0:
                    progress(offset + self.num_timesteps, len(log.episodes))
            return True

    return _Log()


def _abandon(env) -> None:
    """Close a vec env after an error or a signal (Ctrl-C, SIGTERM). A step interrupted between its workers' replies
    leaves some of them unread, and SubprocVecEnv.close() would then wait on them for ever: its worker processes
    are terminated instead (attributes reach through VecEnv wrappers)."""
    processes = getattr(env, "processes", None)
    if processes is None:
        env.close()
        return
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=30)


def train_policy(spec: TrainSpec, settings, resource: Path, live=None,
                 progress: Callable[[int, int], None] | None = None, on_cloned: Callable | None = None):
    """Train one cell; return (model, EpisodeLog, summary dict).

    ``progress(timesteps, episodes)`` is called every 20 finished episodes; ``on_cloned(model)`` once the
    demonstrations are learned, before the first RL step (cells with demonstrations only): the control that
    tells what RL adds (:func:`policy_zip` keeps it).
    """
    import torch

    from pepperlift.rl.representations import get

    torch.set_num_threads(spec.torch_threads)
    device = torch_device(spec.device)
    representation = get(spec.representation)
    build_env(settings, spec.representation, resource).close()  # bad models fail here, with a clear error
    env = make_vec_env(settings, spec.representation, resource, spec.n_envs, spec.seed)
    try:
        kwargs = dict(spec.hyperparameters)
        kwargs["buffer_size"] = buffer_size(env.observation_space, spec.replay_buffer_gb,
                                            int(kwargs.get("buffer_size", SB3_DEFAULT_BUFFER)))
        if spec.n_envs > 1 and "gradient_steps" not in kwargs:
            kwargs["gradient_steps"] = -1  # one update per collected transition, as SB3's 1-env default
        algorithm = algorithm_class(spec.algorithm)
        if spec.uses_demonstrations:
            algorithm = with_behaviour_cloning(algorithm)
        fraction = spec.demonstrations.get("demo_batch_fraction", 0.0)
        mixed = ({"replay_buffer_class": mixed_replay_buffer(), "replay_buffer_kwargs": {"demo_fraction": fraction}}
                 if fraction else {})  # a lever: a share of every batch from the demonstrations
        policy = representation.policy
        if kwargs.get("critic_layer_norm"):  # a lever: LayerNorm in the critic's hidden layers
            from pepperlift.rl.policies import LAYER_NORM_POLICIES

            policy = LAYER_NORM_POLICIES[policy]
        model = algorithm(policy, env, seed=spec.seed, verbose=0, device=device,
                          **_sb3_arguments(kwargs, env.action_space), **mixed)
        # SB3 seeds the action space only; an observation space that something samples from (the pixel
        # cells' does) would otherwise draw its seed from the OS and pickle it into every saved zip.
        model.observation_space.seed(spec.seed)
        log = EpisodeLog(spec.n_envs, settings.env.success_threshold)
        start = time.perf_counter()
        demonstrated = _learn_from_demonstrations(model, env, spec) if spec.uses_demonstrations else None
        if demonstrated and on_cloned is not None:
            on_cloned(model)
        offset = demonstrated["steps"] if demonstrated else 0
        if spec.timesteps - offset < 1:
            raise ValueError(f"{spec.name}: the demonstrations took {offset} of the {spec.timesteps} training "
                             "steps; lower policy.demonstrations.episodes or raise the budget")
        selection = (CheckpointSelection(model, lambda: build_env(settings, spec.representation, resource),
                                         spec.selection, offset) if spec.selection else None)
        try:
            callbacks = [_callback(log, live, progress, offset)] + ([selection.callback()] if selection else [])
            model.learn(total_timesteps=spec.timesteps - offset, callback=callbacks)
            chosen = selection.finish() if selection else None
        finally:
            if selection is not None:
                selection.close()
        seconds = time.perf_counter() - start
        if live is not None and not log.episodes:  # a budget too short to end an episode: still one point
            live.log_metric("timesteps", offset + int(model.num_timesteps))
            live.next_step()
    except BaseException:
        _abandon(env)
        raise
    env.close()
    episodes = log.episodes
    rates = success_rates([e["predicted_success"] for e in episodes], [e["gt_success"] for e in episodes])
    summary = {
        "cell": spec.name, "algorithm": spec.algorithm, "representation": spec.representation, "seed": spec.seed,
        "timesteps": int(model.num_timesteps) + offset, "train_seconds": round(seconds, 1),
        "seconds_per_step": round(seconds / max(1, model.num_timesteps + offset), 4),
        "episodes": len(episodes), "buffer_size": kwargs["buffer_size"],
        # SB3 updates nothing in its first learning_starts steps (uniform random actions): a cut budget may
        # leave a policy with no RL update at all, only what the demonstrations taught it.
        "gradient_updates": int(model._n_updates),
        "hyperparameters": {k: v for k, v in kwargs.items()},
        "paper_protocol": not spec.deviations(), "deviations": spec.deviations(),
        "mean_episode_reward": mean([e["reward"] for e in episodes]),
        **{key: rates[key] for key in ("predicted_success_rate", "gt_success_rate")},
        "mean_episode_length": mean([e["length"] for e in episodes]),
        "first_gt_success_step": first_gt_success(episodes),
        "demonstrations": demonstrated,
        # the demonstrator's takeovers of failing training episodes (a lever; the key only where it is on)
        **({"interventions": model.interventions.summary()} if getattr(model, "interventions", None) else {}),
        "selection": chosen,
        # a cell a GPU trained says so (its numbers may differ from a CPU run's); a CPU cell has no device key
        **({"device": device} if device != "cpu" else {}),
    }
    return model, log, summary


def _learn_from_demonstrations(model, env, spec: TrainSpec) -> dict:
    """Play the demonstrations into the replay buffer, pretrain, and arm the cloning loss (see
    :mod:`pepperlift.rl.demonstrations`); return what was played and fitted."""
    import torch

    from pepperlift.rl.demonstrations import collect, pretrain, tracking_cycles
    from pepperlift.rl.learners import Interventions

    d = spec.demonstrations
    # model.get_env(): the env as SB3 wraps it (image observations transposed to channels first).
    vec_env = model.get_env()
    cycle_for = None if spec.demo_aimer is None else tracking_cycles(spec.demo_aimer, vec_env)  # the cube's grasp
    demos = collect(model, vec_env, [list(c) for c in spec.demo_cycle], d["episodes"], d["sigma"],
                    np.random.default_rng([spec.seed, 8_000_001]), max_steps=spec.timesteps // 2, cycle_for=cycle_for)
    if hasattr(model.replay_buffer, "demo_positions"):  # a mixed buffer: its demonstrations are what is in it now
        model.replay_buffer.demo_positions = model.replay_buffer.pos
    fitted = pretrain(model, demos, d["bc_steps"], d["critic_steps"], spec.seed)
    model.demonstration_pairs = (torch.as_tensor(demos.observations), torch.as_tensor(demos.actions))
    model.bc_weight = float(d["bc_weight"])
    if d.get("intervene_after"):
        model.interventions = Interventions(
            d["intervene_after"], vec_env.num_envs, cycle_for or (lambda i: [list(c) for c in spec.demo_cycle]),
            d["sigma"], np.random.default_rng([spec.seed, 8_000_002]))
    return {**demos.summary(), **fitted}


def first_gt_success(episodes: list[dict]) -> int | None:
    """Timestep at the end of the first training episode with a ground-truth success (None: never)."""
    return next((int(e["timesteps"]) for e in episodes if e["gt_success"]), None)


def _sb3_arguments(hyperparameters: dict, action_space) -> dict:
    """Our hyperparameter names -> SB3 constructor arguments (``action_noise_sigma`` -> Gaussian
    ``action_noise``, ``ou_noise_sigma`` -> Ornstein-Uhlenbeck ``action_noise``; ``critic_layer_norm`` picks the
    policy class instead)."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    arguments = dict(hyperparameters)
    arguments.pop("critic_layer_norm", None)  # the policy class (train_policy), not a constructor argument
    dims = action_space.shape[0]
    sigma = arguments.pop("action_noise_sigma", None)
    if sigma is not None:
        arguments["action_noise"] = NormalActionNoise(np.zeros(dims), np.full(dims, float(sigma)))
    sigma = arguments.pop("ou_noise_sigma", None)
    if sigma is not None:
        arguments["action_noise"] = OrnsteinUhlenbeckActionNoise(np.zeros(dims), np.full(dims, float(sigma)))
    return arguments

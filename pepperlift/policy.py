"""Policy training, saving and safe loading (Stable-Baselines3 DDPG and TD3).

Hyperparameters are SB3's defaults unless a profile overrides them (``policy.hyperparameters``).
Two settings are ours and documented where they are set:

* the replay buffer is capped at ``replay_buffer_gb`` so image observations fit in memory
  (SB3's default of 10^6 transitions of 320x240 images would need 460 GB);
* with ``n_envs`` > 1 parallel environments, ``gradient_steps = -1`` (SB3: "as many gradient
  steps as environment steps in the rollout"), so each collected transition is followed by one
  update, exactly as with SB3's single-env default (``train_freq=1``, ``gradient_steps=1``).

Learners train on the CPU (``policy.device: cpu``) unless the profile asks for a GPU (``auto`` or ``cuda``,
:func:`torch_device`); policies are always loaded onto the CPU to be evaluated.

Policies are saved as SB3 zips, which contain cloudpickled objects: :func:`load_policy`
loads one only after its sha256 matches the manifest written next to it by :func:`save_policy`.
Never load policy files from untrusted sources.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from pepperlift.artifacts import ArtifactError, read_manifest, verified_file, write_manifest
from pepperlift.config import ConfigError, Params, with_setting
from pepperlift.io import canonical_zip, csv_bytes, staged_folder
from pepperlift.demonstrations import with_behaviour_cloning
from pepperlift.evaluation import mean, success_rates

#: Algorithm name -> Stable-Baselines3 class name (resolved lazily; SB3 imports torch). SAC is an extra
#: row (it explores by its entropy term); the paper's Table 1 has DDPG and TD3.
ALGORITHMS = {"ddpg": "DDPG", "td3": "TD3", "sac": "SAC"}
#: The paper trained and tested every policy for 10 000 timesteps.
PAPER_TIMESTEPS = 10_000
SB3_DEFAULT_BUFFER = 1_000_000
POLICY_FILE = "policy.zip"
#: Beside it in a cell trained from demonstrations: the same model right after the demonstrations' pre-training,
#: before any RL step (the behaviour-cloning-only control, scored on the same test episodes).
CLONED_FILE = "cloned.zip"
#: The keys of :func:`train_policy`'s summary that are wall-clock figures: the training stages write them to
#: the cell's timing file (:func:`pepperlift.host.write_timing`), not to its result.
TIMING_KEYS = ("train_seconds", "seconds_per_step")


class PolicyError(ArtifactError):
    """A policy file is missing, tampered with, or does not match what it is loaded for."""


#: The values of ``policy.device``.
DEVICES = ("cpu", "auto", "cuda")


def torch_device(requested: str) -> str:
    """The torch device a learner with ``policy.device`` = ``requested`` trains on: ``cpu`` stays ``cpu``; ``auto``
    is ``cuda`` when torch sees a GPU (under `grid run`, only the one Ray gave the task), else ``cpu``; ``cuda``
    without a GPU is a PolicyError."""
    if requested not in DEVICES:
        raise PolicyError(f"policy.device: {requested!r} is not one of {list(DEVICES)}")
    if requested == "cpu":
        return "cpu"
    import torch

    if torch.cuda.is_available():
        return "cuda"
    if requested == "cuda":
        raise PolicyError("policy.device is cuda but torch sees no GPU here (CUDA_VISIBLE_DEVICES="
                          f"{os.environ.get('CUDA_VISIBLE_DEVICES', 'unset')!r}); set it to auto or cpu")
    return "cpu"


def algorithm_class(name: str):
    import stable_baselines3

    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}")
    return getattr(stable_baselines3, ALGORITHMS[name])


@dataclass(frozen=True)
class TrainSpec:
    """One cell of the training grid."""

    algorithm: str
    representation: str
    seed: int
    timesteps: int
    hyperparameters: dict = field(default_factory=dict)
    n_envs: int = 1
    replay_buffer_gb: float = 4.0
    torch_threads: int = 2
    env_deviations: tuple[str, ...] = ()
    #: ``policy.demonstrations`` as a dict (``{}`` or ``episodes: 0`` = off) and the grasp it plays.
    demonstrations: dict = field(default_factory=dict)
    demo_cycle: tuple[tuple[float, ...], ...] = ()
    #: ``policy.selection`` as a dict (``{}`` = off: the cell keeps its last actor).
    selection: dict = field(default_factory=dict)
    #: ``policy.device``: ``cpu``, ``auto`` (a GPU when torch sees one) or ``cuda`` (a GPU required).
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ValueError(f"policy.device: {self.device!r} is not one of {list(DEVICES)}")
        if self.uses_demonstrations and self.algorithm not in ("ddpg", "td3"):
            raise ValueError(f"policy.demonstrations: behaviour cloning is built for ddpg and td3, not "
                             f"{self.algorithm!r}; set policy.demonstrations.episodes to 0 for it")
        if self.uses_demonstrations and not self.demo_cycle:
            raise ValueError("policy.demonstrations: no grasp commands to demonstrate (demo_cycle is empty)")
        if self.selection and (self.selection.get("every", 0) < 1 or self.selection.get("episodes", 0) < 1):
            raise ValueError(f"policy.selection: every and episodes must be >= 1 when on, got {self.selection}")

    @property
    def uses_demonstrations(self) -> bool:
        return self.demonstrations.get("episodes", 0) > 0

    @classmethod
    def from_params(cls, params, algorithm: str, representation: str, seed: int) -> TrainSpec:
        """The cell (algorithm, representation, seed) of the grid that ``params`` (a ``Params``) configures."""
        from pepperlift.demonstrations import grasp_cycle
        from pepperlift.env import env_deviations

        cfg = params.policy
        demonstrations = cfg.demonstrations.for_representation(representation)
        cycle = (tuple(map(tuple, grasp_cycle(params.demo, params.arm, cfg.demonstrations.aim,
                                                  params.env.action_margin)))
                 if demonstrations else ())
        notes = env_deviations(params.arm, params.env, representation)
        ranges = params.ablation.settings[cfg.setting].get("arm", {}).get("ranges", {})
        if ranges:
            spans = [f"{joint} [{params.arm.ranges[joint][0]:g}, {params.arm.ranges[joint][1]:g}] rad"
                     for joint in sorted(ranges)]
            notes.append(f"arm.ranges set by setting {cfg.setting} (commands -1..1 span them): " + ", ".join(spans))
        selection = cfg.selection.model_dump() if cfg.selection.every > 0 else {}
        return cls(algorithm, representation, seed, cfg.timesteps[representation], dict(cfg.hyperparameters),
                   cfg.n_envs, cfg.replay_buffer_gb, cfg.torch_threads, tuple(notes), demonstrations, cycle, selection,
                   cfg.device)

    @property
    def name(self) -> str:
        return f"{self.algorithm}-{self.representation}-s{self.seed}"

    def deviations(self) -> list[str]:
        """How this cell differs from the paper's protocol (empty = paper protocol)."""
        notes = list(self.env_deviations)
        if self.timesteps != PAPER_TIMESTEPS:
            notes.append(f"{self.timesteps} training timesteps (paper: {PAPER_TIMESTEPS})")
        if self.hyperparameters:
            notes.append("SB3 hyperparameters overridden: " + ", ".join(
                f"{k}={v}" for k, v in sorted(self.hyperparameters.items())))
        if self.uses_demonstrations:
            d = self.demonstrations
            notes.append(f"learns from up to {d['episodes']} scripted grasp demonstrations (noise sigma "
                         f"{d['sigma']:g}, at most half the budget, their steps counted in it): the actor cloned from those the reward model ended "
                         f"({d['bc_steps']} steps), the critic pre-fitted ({d['critic_steps']} updates), cloning "
                         f"loss weight {d['bc_weight']:g} during training")
            if d.get("aim"):
                notes.append("the demonstrated grasp re-aimed: " + ", ".join(
                    f"{k}={v}" for k, v in sorted(d["aim"].items())))
        if self.selection:
            s = self.selection
            notes.append(f"the actor kept is the checkpoint (every {s['every']} steps, and the last) whose "
                         f"{s['episodes']} deterministic episodes (seeds {s['seed']} + k) the reward model ended "
                         "most often (SB3 EvalCallback-style selection)")
        return notes


def check_names(params: Params, source: str = "params.yaml") -> None:
    """Raise ConfigError naming each algorithm or representation of ``params`` that no registry knows."""
    from pepperlift.representations import get as get_representation

    problems = [f"{source}: policy.algorithms: unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}"
                for name in params.policy.algorithms if name not in ALGORITHMS]
    named = [("policy.representations", name) for name in params.policy.representations]
    named += [("policy.demonstrations: per_representation", name)
              for name in params.policy.demonstrations.per_representation]
    named.append(("ablation.representation", params.ablation.representation))
    for key, name in named:
        try:
            get_representation(name)
        except ValueError as error:
            problems.append(f"{source}: {key}: {error}")
    if problems:
        raise ConfigError("\n".join(problems))


def grid_params(params: Params, setting: str | None = None) -> Params:
    """``params`` as a policy trains with them: the lever setting ``ablation.settings[setting]`` (default
    ``policy.setting``) merged in, every algorithm and representation name checked, in every setting of
    ``ablation.settings`` (a bad one fails the first stage that reads the grid, not its own cell, hours later)."""
    check_names(params)
    for name in params.ablation.settings:
        check_names(with_setting(params, name), source=f"params.yaml + ablation.settings.{name}")
    return with_setting(params, params.policy.setting if setting is None else setting)


def grid_cell(params: Params, algorithm: str, representation: str, seed: int) -> TrainSpec:
    """The TrainSpec of one cell of the grid; ConfigError if the grid (``policy.cells()``) has no such cell."""
    cfg = params.policy
    for value, allowed, key in ((algorithm, cfg.algorithms, "algorithms"),
                                (representation, cfg.representations, "representations")):
        if value not in allowed:
            raise ConfigError(f"{value!r} is not in policy.{key} {list(allowed)}")
    seeds = [s for algo, rep, s in cfg.cells() if (algo, rep) == (algorithm, representation)]
    if seed not in seeds:
        raise ConfigError(f"seed {seed} is not one of {representation}'s seeds {seeds} (policy.seeds, "
                          "policy.extra_seeds)")
    return TrainSpec.from_params(params, algorithm, representation, seed)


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

    from pepperlift.env import make
    from pepperlift.representations import wrap

    threadpool_limits(limits=1, user_api="blas")
    return wrap(make(settings), representation, resource)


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


def train_policy(spec: TrainSpec, settings, resource: Path, live=None,
                 progress: Callable[[int, int], None] | None = None, on_cloned: Callable | None = None):
    """Train one cell; return (model, EpisodeLog, summary dict).

    ``progress(timesteps, episodes)`` is called every 20 finished episodes; ``on_cloned(model)`` once the
    demonstrations are learned, before the first RL step (cells with demonstrations only): the control that
    tells what RL adds (:func:`policy_zip` keeps it).
    """
    import torch

    from pepperlift.representations import get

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
        model = algorithm(representation.policy, env, seed=spec.seed, verbose=0, device=device,
                          **_sb3_arguments(kwargs, env.action_space))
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
    finally:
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
        "selection": chosen,
        # a cell a GPU trained says so (its numbers may differ from a CPU run's); a CPU cell has no device key
        **({"device": device} if device != "cpu" else {}),
    }
    return model, log, summary


class CheckpointSelection:
    """Score the actor every ``selection['every']`` training steps (and at the end) on deterministic episodes in
    an env of its own, and keep the best checkpoint: the highest rate of episodes the reward model ended, ties to
    the later one. The simulator's ground truth of those episodes is recorded, never used to choose. The training
    itself is untouched: predict is deterministic and the scoring env has its own seeds. The env is built by
    ``make_env`` when the first checkpoint is scored (a budget that passes none builds nothing)."""

    def __init__(self, model, make_env, selection: dict, offset: int = 0) -> None:
        self.model, self.make_env, self.env, self.offset = model, make_env, None, offset
        self.every, self.episodes, self.seed = selection["every"], selection["episodes"], selection["seed"]
        self.next_step = self.every * (offset // self.every + 1)
        self.checkpoints: list[dict] = []
        self.best: tuple[float, dict] | None = None

    def score(self, step: int) -> None:
        """Play the scoring episodes with the current actor; keep its weights if it is the best so far."""
        from pepperlift.evaluation import evaluate, summarize

        if self.env is None:
            self.env = self.make_env()
        figures = summarize(evaluate(self.model, self.env, 1, self.seed, self.episodes))
        rate = figures["predicted_success_rate"]
        self.checkpoints.append({"step": step, "predicted_success_rate": rate, "avg_reward": figures["avg_reward"],
                                 "gt_success_rate": figures["gt_success_rate"]})
        if self.best is None or rate >= self.best[0]:
            state = {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}
            self.best = (rate, {"step": step, "state": state})

    def callback(self):
        """The SB3 callback that scores each checkpoint as training passes it (at the start of a rollout, when the
        actor has been updated on every transition collected so far)."""
        from stable_baselines3.common.callbacks import BaseCallback

        selection = self

        class _Select(BaseCallback):
            def _on_rollout_start(self) -> None:  # after SB3's updates on every step so far
                step = selection.offset + self.num_timesteps
                if step >= selection.next_step:
                    selection.score(step)
                    selection.next_step += selection.every * ((step - selection.next_step) // selection.every + 1)

            def _on_step(self) -> bool:
                return True

        return _Select()

    def finish(self) -> dict:
        """Score the last actor (unless just scored), load the best checkpoint into the model; return the record.
        A budget that passed no checkpoint has one candidate, the last actor: it is kept unscored."""
        last = self.offset + int(self.model.num_timesteps)
        if not self.checkpoints:
            return {"every": self.every, "episodes": self.episodes, "seed": self.seed, "chosen_step": last,
                    "chosen_predicted_success_rate": None, "checkpoints": []}
        if self.checkpoints[-1]["step"] != last:
            self.score(last)
        rate, best = self.best
        self.model.policy.load_state_dict(best["state"])
        return {"every": self.every, "episodes": self.episodes, "seed": self.seed, "chosen_step": best["step"],
                "chosen_predicted_success_rate": rate, "checkpoints": self.checkpoints}

    def close(self) -> None:
        """Close the scoring env if one was built."""
        if self.env is not None:
            self.env.close()
            self.env = None


def _learn_from_demonstrations(model, env, spec: TrainSpec) -> dict:
    """Play the demonstrations into the replay buffer, pretrain, and arm the cloning loss (see
    :mod:`pepperlift.demonstrations`); return what was played and fitted."""
    import torch

    from pepperlift.demonstrations import collect, pretrain

    d = spec.demonstrations
    # model.get_env(): the env as SB3 wraps it (image observations transposed to channels first).
    demos = collect(model, model.get_env(), [list(c) for c in spec.demo_cycle], d["episodes"], d["sigma"],
                    np.random.default_rng([spec.seed, 8_000_001]), max_steps=spec.timesteps // 2)
    fitted = pretrain(model, demos, d["bc_steps"], d["critic_steps"], spec.seed)
    model.demonstration_pairs = (torch.as_tensor(demos.observations), torch.as_tensor(demos.actions))
    model.bc_weight = float(d["bc_weight"])
    return {**demos.summary(), **fitted}


def first_gt_success(episodes: list[dict]) -> int | None:
    """Timestep at the end of the first training episode with a ground-truth success (None: never)."""
    return next((int(e["timesteps"]) for e in episodes if e["gt_success"]), None)


def _sb3_arguments(hyperparameters: dict, action_space) -> dict:
    """Our hyperparameter names -> SB3 constructor arguments (``action_noise_sigma`` -> Gaussian
    ``action_noise``, ``ou_noise_sigma`` -> Ornstein-Uhlenbeck ``action_noise``)."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    arguments = dict(hyperparameters)
    dims = action_space.shape[0]
    sigma = arguments.pop("action_noise_sigma", None)
    if sigma is not None:
        arguments["action_noise"] = NormalActionNoise(np.zeros(dims), np.full(dims, float(sigma)))
    sigma = arguments.pop("ou_noise_sigma", None)
    if sigma is not None:
        arguments["action_noise"] = OrnsteinUhlenbeckActionNoise(np.zeros(dims), np.full(dims, float(sigma)))
    return arguments


_ADDRESS = re.compile(r" at 0x[0-9a-f]+")


def _canonical_sb3_entry(name: str, data: bytes) -> bytes:
    """One entry of an SB3 zip without what changes from save to save: ``data``'s ``start_time`` (the training's
    start, which ``learn`` sets again) and the memory addresses in the readable descriptions SB3 writes beside
    each pickled object (the loader reads only ``:serialized:``); ``system_info.txt`` without its OS line (the
    kernel build: the same policy trained on another machine is the same file)."""
    if name == "data":
        saved = json.loads(data)
        if "start_time" in saved:
            saved["start_time"] = 0
        for value in saved.values():
            if isinstance(value, dict) and ":serialized:" in value:
                value.update({key: _ADDRESS.sub(" at 0x0", text) for key, text in value.items()
                              if key != ":serialized:" and isinstance(text, str)})
        return json.dumps(saved, indent=4).encode()  # as SB3 writes it
    if name == "system_info.txt":
        return b"".join(line for line in data.splitlines(keepends=True) if not line.startswith(b"- OS:"))
    return data


def policy_zip(model) -> bytes:
    """The SB3 zip of ``model`` as it is now, canonical: it depends on the policy only (no save time or memory
    addresses: :func:`_canonical_sb3_entry`), so a rerun that trains the same weights writes the same bytes."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / POLICY_FILE
        model.save(path)
        return canonical_zip(path, _canonical_sb3_entry).read_bytes()


def save_policy(model, out_dir: Path, spec: TrainSpec, extra_files: dict[str, bytes] | None = None,
                cloned: bytes | None = None) -> Path:
    """Write ``policy.zip`` (:func:`policy_zip`), ``cloned.zip`` when ``cloned`` is given (the model after its
    demonstrations, :data:`CLONED_FILE`), the extra files and a sha256 manifest into ``out_dir``, atomically."""
    files = {POLICY_FILE: policy_zip(model), **({CLONED_FILE: cloned} if cloned is not None else {}),
             **(extra_files or {})}
    with staged_folder(out_dir) as staging:
        for name, data in files.items():
            (staging / name).write_bytes(data)
        write_manifest(staging, list(files), algorithm=spec.algorithm,
                       representation=spec.representation, seed=spec.seed, timesteps=spec.timesteps)
    return Path(out_dir)


def load_policy(folder: Path, env=None, file: str = POLICY_FILE):
    """Load a policy saved by :func:`save_policy` (``file``: :data:`POLICY_FILE`, or :data:`CLONED_FILE` for the
    model after its demonstrations), after checking its sha256 (SB3 zips hold pickles)."""
    folder = Path(folder)
    manifest = read_manifest(folder, PolicyError)
    algorithm = manifest.get("algorithm")
    if algorithm not in ALGORITHMS:
        raise PolicyError(f"{folder}: manifest names unknown algorithm {algorithm!r}")
    path = verified_file(folder, file, PolicyError)
    try:
        return algorithm_class(algorithm).load(path, env=env, device="cpu"), manifest
    except Exception as error:  # SB3/zipfile/torch raise many kinds
        raise PolicyError(f"{path}: cannot be loaded as an SB3 {ALGORITHMS[algorithm]} policy ({error})") from None


def load_trained_cell(spec: TrainSpec, settings, policies: Path, representations: Path):
    """The trained policy of grid cell ``spec`` from ``policies/<cell>`` (manifest checked against the cell), its
    manifest, and a fresh env of its representation (from ``representations/<name>``), with torch limited to the
    cell's threads. PolicyError if the policy is missing, tampered with or another cell's."""
    import torch

    torch.set_num_threads(spec.torch_threads)
    model, manifest = load_policy(Path(policies) / spec.name)
    if (manifest["representation"], manifest["seed"]) != (spec.representation, spec.seed):
        raise PolicyError(f"{Path(policies) / spec.name}: manifest says {manifest['representation']} seed "
                          f"{manifest['seed']}, not the cell's {spec.representation} seed {spec.seed}")
    return model, manifest, build_env(settings, spec.representation, Path(representations) / spec.representation)

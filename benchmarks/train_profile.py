"""Where a rewards15 training's time goes: one training exactly as the ablation cell trains it (a lever setting
merged over params), with timers on its parts. Run after `dvc repro` has built models/reward and
models/representations/rewards15:

    python benchmarks/train_profile.py [--setting NAME] [--algo td3] [--seed 0] [--timesteps 10000]

Parts: the demonstrations (playing them, behaviour cloning and the critic pre-fit, each timed), the checkpoint
scoring of `policy.selection`, and the RL loop, split into the vectorised env's steps (the worker processes'
automatic resets included), its explicit resets, SB3's gradient updates and the cloning loss after them, and the
rest (SB3's bookkeeping, replay buffer, callbacks). Env time inside the demonstrations and the scoring is counted
in those parts, not in the loop's. Prints the table and writes
metrics/benchmark_train_profile.json. The timers cost a few microseconds per call (no cProfile).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from pepperlift.core import numerics  # noqa: E402

numerics.pin()  # before TensorFlow, torch or MKL load, as every stage does

from pepperlift.config.params import read_params  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

from pepperlift.rl import demonstrations, learners, training  # noqa: E402
from pepperlift.rl import spec as cell_spec  # noqa: E402
from pepperlift.rl.env import EnvSettings  # noqa: E402
from pepperlift.core.host import cpu  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import ALGORITHMS, TrainSpec, grid_params  # noqa: E402

SECONDS: defaultdict[str, float] = defaultdict(float)
CALLS: defaultdict[str, int] = defaultdict(int)
PHASE = ["learn"]  # the part the env's time is charged to: learn, demonstrations or selection


def timed(name: str | None, function, phase: str | None = None, per_phase: bool = False):
    """``function`` with its wall time added to SECONDS[name] (to ``<name or function>@<phase>`` when ``name`` is
    None or ``per_phase``), and ``phase`` set while it runs."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        key = f"{name or function.__name__}@{PHASE[-1]}" if name is None or per_phase else name
        if phase:
            PHASE.append(phase)
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            SECONDS[key] += time.perf_counter() - start
            CALLS[key] += 1
            if phase:
                PHASE.pop()

    return wrapper


def install_timers(algorithm: str) -> None:
    """Wrap the parts of pepperlift.rl.training.train_policy this benchmark reports (module and class attributes)."""
    base = cell_spec.algorithm_class(algorithm)
    base.train = timed("sb3_updates", base.train, per_phase=True)  # the critic pre-fit calls it too
    clone = learners.with_behaviour_cloning

    def with_timed_cloning(algorithm_class):
        cls = clone(algorithm_class)
        cls.train = timed("sb3_updates_and_cloning_loss", cls.train, per_phase=True)
        return cls

    training.with_behaviour_cloning = with_timed_cloning
    training._learn_from_demonstrations = timed("demonstrations", training._learn_from_demonstrations, "demonstrations")
    demonstrations.collect = timed("demonstrations_play", demonstrations.collect)
    demonstrations.pretrain = timed("demonstrations_pretrain", demonstrations.pretrain)
    training.CheckpointSelection.score = timed("selection", training.CheckpointSelection.score, "selection")
    for vec_class in (DummyVecEnv, SubprocVecEnv):  # the training envs (in worker processes when n_envs > 1)
        vec_class.step_wait = timed(None, vec_class.step_wait)
        vec_class.reset = timed(None, vec_class.reset)


def table(total: float) -> dict[str, float]:
    """The parts, in seconds, that add up to ``total`` (the training's wall time)."""
    updates_total = SECONDS.get("sb3_updates_and_cloning_loss@learn", SECONDS["sb3_updates@learn"])
    parts = {
        "demonstrations_play": SECONDS["demonstrations_play"],
        "demonstrations_pretrain": SECONDS["demonstrations_pretrain"],
        "selection": SECONDS["selection"],
        "learn_env_step": SECONDS["step_wait@learn"],  # the workers' automatic resets included
        "learn_env_reset": SECONDS["reset@learn"],
        "learn_sb3_updates": SECONDS["sb3_updates@learn"],
        "learn_cloning_loss": updates_total - SECONDS["sb3_updates@learn"],
        "demonstrations_rest": SECONDS["demonstrations"] - SECONDS["demonstrations_play"]
                               - SECONDS["demonstrations_pretrain"],
    }
    parts["learn_rest"] = total - sum(parts.values())
    return {key: round(value, 1) for key, value in parts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", help="a name under ablation.settings (default: policy.setting)")
    parser.add_argument("--algo", default="td3", choices=sorted(ALGORITHMS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, default=10_000)
    args = parser.parse_args()
    if args.timesteps < 1:
        parser.error(f"--timesteps must be at least 1, got {args.timesteps}")
    params = read_params(ROOT / "params.yaml", then=lambda base: grid_params(base, args.setting))
    setting = args.setting or params.policy.setting
    spec = dataclasses.replace(TrainSpec.from_params(params, args.algo, "rewards15", args.seed),
                               timesteps=args.timesteps)
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    install_timers(args.algo)
    start = time.perf_counter()
    _, log, summary = training.train_policy(spec, settings, ROOT / "models" / "representations" / "rewards15")
    total = time.perf_counter() - start
    parts = table(summary["train_seconds"])
    calls = {key: CALLS[key] for key in ("step_wait@learn", "reset@learn", "sb3_updates@learn", "selection")}
    for key, seconds in parts.items():
        print(f"{key:26s} {seconds:8.1f} s  {100 * seconds / summary['train_seconds']:5.1f} %")
    print(f"{'train_seconds':26s} {summary['train_seconds']:8.1f} s  (with env builds: {total:.1f} s); "
          f"{len(log.episodes)} episodes; calls {calls}")
    write_json(ROOT / "metrics" / "benchmark_train_profile.json", {
        "command": "python benchmarks/train_profile.py " + " ".join(sys.argv[1:]), "setting": setting,
        "cell": spec.name, "timesteps": args.timesteps, "train_seconds": summary["train_seconds"],
        "seconds_with_env_builds": round(total, 1), "episodes": len(log.episodes), "parts_seconds": parts,
        "calls": calls, "gradient_updates": summary["gradient_updates"], "host": cpu(),
    })


if __name__ == "__main__":
    main()

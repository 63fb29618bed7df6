"""Benchmark one env step, broken down, and (optionally) a whole rewards15 training run.

Run after `dvc repro` has built models/reward and models/representations (default profile):
  .venv/bin/python benchmarks/env_bench.py [--repeats N] [--full-run]
Prints the figures and writes metrics/benchmark_env.json. Parts of one step: physics (one
action), the 160x120 reward frame, the reward model, each representation's observation, and
one SB3 learner update (batch 256, the default) per algorithm and policy network. --full-run
trains DDPG on rewards15 for 10 000 steps exactly as the train_policy stage does (target:
<= 10 minutes on 2 cores; the paper: 4 h 45 per policy).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from common import load_params  # noqa: E402
from pepperlift.env import EnvSettings, make  # noqa: E402
from pepperlift.io import write_json  # noqa: E402
from pepperlift.policy import PAPER_TIMESTEPS, TrainSpec, algorithm_class, train_policy  # noqa: E402
from pepperlift.representations import REPRESENTATIONS, wrap  # noqa: E402
from pepperlift.timing import timed_ms  # noqa: E402

TARGET_REWARDS15_SECONDS = 600.0


def learner_update_ms(algorithm: str, env, repeats: int) -> dict:
    """One SB3 gradient step (default batch size 256, sampled from 64 collected transitions)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec = DummyVecEnv([lambda: env])
    policy = "CnnPolicy" if len(env.observation_space.shape) == 3 else "MlpPolicy"
    model = algorithm_class(algorithm)(policy, vec, buffer_size=1000, learning_starts=10**9, seed=0, device="cpu")
    model.learn(64)  # collect only (no update before learning_starts)
    return timed_ms(lambda: model.train(gradient_steps=1, batch_size=model.batch_size), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--full-run", action="store_true", help="also time a 10 000-step DDPG rewards15 run")
    parser.add_argument("--out", type=Path, default=ROOT / "metrics" / "benchmark_env.json")
    args = parser.parse_args()
    params = load_params()
    import torch

    torch.set_num_threads(params.policy.torch_threads)
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resources = ROOT / "models" / "representations"
    rng = np.random.default_rng(params.seed)
    actions = iter(rng.uniform(-1, 1, size=(100_000, 4)).astype(np.float32))

    base = make(settings).unwrapped
    base.reset(seed=params.seed)
    width, height = params.env.reward_camera
    parts = {
        "physics_action": timed_ms(lambda: base.scene.act(next(actions)), args.repeats),
        f"render_{width}x{height}": timed_ms(lambda: base.scene.render(width, height), args.repeats),
    }
    frame = base.scene.render(width, height)
    parts["reward_model"] = timed_ms(lambda: base.reward_model(frame), args.repeats * 4)
    observations, steps, learner = {}, {}, {}
    for name in params.policy.representations:
        env = wrap(make(settings), name, resources / name)
        env.reset(seed=params.seed)
        wrapper = env
        while not hasattr(wrapper, "observation") and hasattr(wrapper, "env"):
            wrapper = wrapper.env
        if hasattr(wrapper, "observation") and name != "rewards15":
            def observe(w=wrapper):
                w.env.unwrapped.clear_frame_cache()  # time a fresh render + features
                return w.observation(frame)
            observations[name] = timed_ms(observe, args.repeats)
        steps[name] = timed_ms(lambda e=env: e.step(next(actions)), args.repeats)
        kind = REPRESENTATIONS[name].policy
        for algorithm in params.policy.algorithms:
            key = f"{algorithm}_{name}"
            learner[key] = learner_update_ms(algorithm, env, max(3, args.repeats // 10 if kind == "CnnPolicy"
                                                                   else args.repeats))
            print(f"learner update {key}: {learner[key]['p50_ms']:.1f} ms", flush=True)
        env.close()
    base.close()
    report = {
        "command": "python benchmarks/env_bench.py --repeats %d%s" % (args.repeats, " --full-run" * args.full_run),
        "profile": params.profile, "n_envs": params.policy.n_envs,
        "step_parts": parts, "observation_only": observations, "env_step_by_representation": steps,
        "learner_update_batch256": learner,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "python": platform.python_version(),
    }
    if args.full_run:
        spec = TrainSpec("ddpg", "rewards15", 0, PAPER_TIMESTEPS, {}, params.policy.n_envs,
                         params.policy.replay_buffer_gb, params.policy.torch_threads)
        start = time.perf_counter()
        _, _, summary = train_policy(spec, settings, resources / "rewards15")
        seconds = time.perf_counter() - start
        report["rewards15_ddpg_10k"] = {"seconds": round(seconds, 1), "target_seconds": TARGET_REWARDS15_SECONDS,
                                        "meets_target": seconds <= TARGET_REWARDS15_SECONDS,
                                        "episodes": summary["episodes"]}
    for section in ("step_parts", "observation_only", "env_step_by_representation", "learner_update_batch256"):
        for key, value in report[section].items():
            print(f"{section:28s} {key:28s} p50 {value['p50_ms']:9.2f} ms  p95 {value['p95_ms']:9.2f} ms")
    if args.full_run:
        print("rewards15 DDPG 10k steps:", report["rewards15_ddpg_10k"])
    write_json(args.out, report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

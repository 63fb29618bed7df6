"""Benchmark one env step, broken down, and (optionally) a whole rewards15 training run.

Run after `dvc repro` has built models/reward and models/representations (default profile):
  .venv/bin/python benchmarks/env_bench.py [--repeats N] [--full-run [--runs K]]
Prints the figures and writes metrics/benchmark_env.json. Parts of one step: physics (one
action), the 160x120 reward frame, the reward model, each representation's observation, and
one SB3 learner update (batch 256, the default) per algorithm and policy network. --full-run
trains DDPG on rewards15 for 10 000 steps exactly as the train_policy stage does (with the lever
setting of policy.setting), K times
(default 3; target: median <= 10 minutes on 2 cores; the paper: 4 h 45 per policy).

The host's speed varies (this VM: the same 2000-step run took 70 s and, minutes later, 129 s),
so each full run also records a host probe before and after it (physics of one action and one
DDPG rewards15 learner update, p50: fixed work, so a slower probe means a slower host), the CPU
steal share during the run (Linux /proc/stat) and the time at every 1000 steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from pepperlift.core import numerics  # noqa: E402

numerics.pin()  # before TensorFlow, torch or MKL load, as every stage does

from pepperlift.config.params import read_params  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import PAPER_TIMESTEPS, TrainSpec, algorithm_class, grid_params  # noqa: E402
from pepperlift.rl.training import train_policy
from pepperlift.rl.representations import REPRESENTATIONS, wrap  # noqa: E402
from pepperlift.core.timing import timed_ms  # noqa: E402

TARGET_REWARDS15_SECONDS = 600.0
PROBE_REPEATS = 30


def cpu_jiffies() -> tuple[int, int] | None:
    """(all, steal) CPU time of the machine so far from /proc/stat, or None off Linux."""
    try:
        first = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = (int(v) for v in first[1:9])
    return user + nice + system + idle + iowait + irq + softirq + steal, steal


def steal_percent(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """Share of all CPU time (both cores) the hypervisor took between two :func:`cpu_jiffies`."""
    if before is None or after is None or after[0] <= before[0]:
        return None
    return round(100.0 * (after[1] - before[1]) / (after[0] - before[0]), 2)


def host_probe(settings, resources: Path, seed: int) -> dict:
    """Fixed work timed now: physics of one action and one DDPG rewards15 learner update (p50 ms)."""
    env = wrap(make(settings), "rewards15", resources / "rewards15")
    env.reset(seed=seed)
    actions = iter(np.random.default_rng(seed).uniform(-1, 1, size=(PROBE_REPEATS + 1, 4)))
    physics = timed_ms(lambda: env.unwrapped.scene.act(next(actions)), PROBE_REPEATS)
    update = learner_update_ms("ddpg", env, PROBE_REPEATS)
    env.close()
    return {"physics_action_p50_ms": physics["p50_ms"], "ddpg_rewards15_update_p50_ms": update["p50_ms"]}


def timed_full_run(spec: TrainSpec, settings, resources: Path, seed: int) -> dict:
    """One 10 000-step run as the stage trains it, with host probes, CPU steal and a timeline."""
    probe_before = host_probe(settings, resources, seed)
    timeline: list[dict] = []
    start = time.perf_counter()

    def progress(steps: int, episodes: int) -> None:  # every 20 episodes
        if not timeline or timeline[-1]["steps"] != steps:  # both envs can end an episode in one step
            timeline.append({"steps": steps, "seconds": round(time.perf_counter() - start, 1)})

    jiffies = cpu_jiffies()
    _, _, summary = train_policy(spec, settings, resources / "rewards15", progress=progress)
    seconds = time.perf_counter() - start
    steal = steal_percent(jiffies, cpu_jiffies())
    return {"seconds": round(seconds, 1), "train_seconds": summary["train_seconds"],
            "episodes": summary["episodes"], "cpu_steal_percent": steal, "timeline": timeline,
            "host_probe_before": probe_before, "host_probe_after": host_probe(settings, resources, seed)}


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
    parser.add_argument("--full-run", action="store_true", help="also time 10 000-step DDPG rewards15 runs")
    parser.add_argument("--runs", type=int, default=3, help="how many full runs (default 3)")
    parser.add_argument("--out", type=Path, default=ROOT / "metrics" / "benchmark_env.json")
    args = parser.parse_args()
    if args.repeats < 1 or args.runs < 1:
        parser.error(f"--repeats and --runs must be >= 1, got {args.repeats} and {args.runs}")
    params = read_params(ROOT / "params.yaml", then=grid_params)  # what the grid trains with (policy.setting)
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
        "command": "python benchmarks/env_bench.py --repeats %d%s" % (
            args.repeats, f" --full-run --runs {args.runs}" * args.full_run),
        "profile": params.profile, "setting": params.policy.setting, "n_envs": params.policy.n_envs,
        "step_parts": parts, "observation_only": observations, "env_step_by_representation": steps,
        "learner_update_batch256": learner,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "python": platform.python_version(),
    }
    if args.full_run:
        spec = dataclasses.replace(TrainSpec.from_params(params, "ddpg", "rewards15", 0), timesteps=PAPER_TIMESTEPS)
        runs = []
        for index in range(args.runs):
            runs.append(timed_full_run(spec, settings, resources, params.seed))
            print(f"full run {index + 1}/{args.runs}: {runs[-1]['seconds']} s, "
                  f"steal {runs[-1]['cpu_steal_percent']} %, timeline {runs[-1]['timeline']}", flush=True)
        seconds = sorted(run["seconds"] for run in runs)
        median = round(statistics.median(seconds), 1)
        report["rewards15_ddpg_10k"] = {
            "median_seconds": median, "min_seconds": seconds[0], "max_seconds": seconds[-1],
            "target_seconds": TARGET_REWARDS15_SECONDS, "meets_target": median <= TARGET_REWARDS15_SECONDS,
            "runs_within_target": sum(value <= TARGET_REWARDS15_SECONDS for value in seconds), "runs": runs}
    for section in ("step_parts", "observation_only", "env_step_by_representation", "learner_update_batch256"):
        for key, value in report[section].items():
            print(f"{section:28s} {key:28s} p50 {value['p50_ms']:9.2f} ms  p95 {value['p95_ms']:9.2f} ms")
    if args.full_run:
        result = report["rewards15_ddpg_10k"]
        print(f"rewards15 DDPG 10k steps: median {result['median_seconds']} s "
              f"(min {result['min_seconds']}, max {result['max_seconds']}; target {TARGET_REWARDS15_SECONDS:.0f} s; "
              f"{result['runs_within_target']}/{len(result['runs'])} runs within it)")
    write_json(args.out, report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

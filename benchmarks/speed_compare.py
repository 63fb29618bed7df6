"""Today's settings against faster ones, in one run on one machine: what a speed lever saves, and whether the
grasp holds.

Run after `dvc repro` has built models/reward and models/representations (default profile):
  .venv/bin/python benchmarks/speed_compare.py --set arm.joint_speed=3.0 [--set scene.physics_hz=200 ...]
      [--rounds 4] [--steps 40] [--grasp-episodes 200] [--train] [--out metrics/benchmark_speed.json]

"Before" is what the grid trains with (params.yaml with its lever setting ``policy.setting``); "after" is that with
every ``--set KEY=VALUE`` merged over it (a dotted key of params.yaml, the value read as YAML), validated as the
stages validate params. Both are timed alternately, ``--rounds`` times each (before, after, before, ...), so a host
that slows down mid-run slows both alike; each figure is the median over the rounds of each round's median:

- ``env_step_rewards15``: one ``rewards15`` env step (a reach action's physics, the reward frame, the reward model)
  on the same seeded random actions;
- ``learner_update_rewards15``: one DDPG learner update (batch 256; the learner levers, if any, are in ``--set``);
- ``train_rewards15_10k`` (``--train``): one 10 000-step DDPG ``rewards15`` training each, as the stage trains it.

The grasp is judged on the validation resets (seeds ``ablation.validation_seed + k``, never the test episodes): the
scripted demonstrator (the setting's grasp and retries, clean) plays ``--grasp-episodes`` of them in both, and
``grasp.holds`` says whether "after"'s ground-truth success lies within the 95 % Wilson interval of "before"'s. A
lever stays off by default unless it holds (docs/benchmarks.md). Writes ``--out`` with the host.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import yaml

from env_bench import ROOT, learner_update_ms, timed_full_run  # noqa: E402  (pins the numerics first)
from pepperlift.config.base import ConfigError  # noqa: E402
from pepperlift.config.params import read_params, with_overrides  # noqa: E402
from pepperlift.core.host import cpu  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.demonstrations import GraspAimer, ScriptedDemonstrator  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.rl.evaluation import evaluate, summarize  # noqa: E402
from pepperlift.rl.representations import wrap  # noqa: E402
from pepperlift.rl.spec import PAPER_TIMESTEPS, TrainSpec, grid_params  # noqa: E402


def parse_sets(items: list[str]) -> dict:
    """``["arm.joint_speed=3.0", ...]`` as the nested overrides ``{"arm": {"joint_speed": 3.0}}``."""
    overrides: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with a dotted key of params.yaml")
        *parents, leaf = key.split(".")
        node = overrides
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part} is set to a value by an earlier --set")
        node[leaf] = yaml.safe_load(value)
    return overrides


def env_step_ms(settings, resources: Path, steps: int, seed: int) -> float:
    """Median ms of one ``rewards15`` env step over ``steps`` seeded random actions (resets not timed)."""
    env = wrap(make(settings), "rewards15", resources / "rewards15")
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, 4)).astype(np.float32)
    env.reset(seed=seed)
    times = []
    for action in actions:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        times.append((time.perf_counter() - start) * 1000.0)
        if terminated or truncated:
            env.reset(seed=seed + len(times))
    env.close()
    return statistics.median(times)


def grasp_on_validation(params, settings, episodes: int) -> dict:
    """The clean scripted grasp of ``params``'s setting on the first ``episodes`` validation resets."""
    demos = params.policy.demonstrations
    aimer = GraspAimer(params.demo, params.arm, demos.aim, params.env.action_margin)
    env = make(settings)
    start = time.perf_counter()
    try:
        played = evaluate(ScriptedDemonstrator(aimer.cycle(), 0.0, params.seed, aimer, env), env, 0,
                          params.ablation.validation_seed,
                          episodes)
    finally:
        env.close()
    figures = summarize(played)
    kept = ("gt_success_rate", "gt_success_ci95", "predicted_success_rate", "disagreement_rate", "episodes",
            "timesteps")
    return {key: figures[key] for key in kept} | {
        "seconds": round(time.perf_counter() - start, 1), "gt_failures": [e.seed for e in played if not e.gt_success]}


def ratio(before: float, after: float) -> float:
    return round(before / after, 3) if after > 0 else float("inf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", required=True,
                        help="a param of 'after' (repeatable), e.g. arm.joint_speed=3.0")
    parser.add_argument("--rounds", type=int, default=4, help="alternating rounds of each timing (default 4)")
    parser.add_argument("--steps", type=int, default=40, help="env steps per round (default 40)")
    parser.add_argument("--updates", type=int, default=30, help="learner updates per round (default 30)")
    parser.add_argument("--grasp-episodes", type=int, default=200, help="validation resets (0: no grasp check)")
    parser.add_argument("--train", action="store_true", help="also time a 10 000-step training of each")
    parser.add_argument("--out", type=Path, default=ROOT / "metrics" / "benchmark_speed.json")
    args = parser.parse_args()
    if min(args.rounds, args.steps, args.updates) < 1 or args.grasp_episodes < 0:
        parser.error("--rounds, --steps and --updates must be >= 1 and --grasp-episodes >= 0")
    try:
        overrides = parse_sets(args.sets)
        before = read_params(ROOT / "params.yaml", then=grid_params)  # what the grid trains with
        after = with_overrides(before, overrides, source="params.yaml + --set")
    except ConfigError as error:
        parser.exit(2, f"error: {error}\n")
    import torch

    torch.set_num_threads(before.policy.torch_threads)
    resources = ROOT / "models" / "representations"
    configs = {name: (p, EnvSettings.from_params(p, ROOT / "models" / "reward", reward_threads=1))
               for name, p in (("before", before), ("after", after))}
    steps = {"before": [], "after": []}
    updates = {"before": [], "after": []}
    for index in range(args.rounds):
        for name, (p, settings) in configs.items():
            steps[name].append(env_step_ms(settings, resources, args.steps, p.seed + index))
            env = wrap(make(settings), "rewards15", resources / "rewards15")
            env.reset(seed=p.seed)
            updates[name].append(learner_update_ms("ddpg", env, args.updates)["p50_ms"])
            env.close()
        print(f"round {index + 1}/{args.rounds}: env step {steps['before'][-1]:.1f} -> {steps['after'][-1]:.1f} ms, "
              f"update {updates['before'][-1]:.1f} -> {updates['after'][-1]:.1f} ms", flush=True)
    flags = [f"--set {s}" for s in args.sets] + [f"--rounds {args.rounds}", f"--steps {args.steps}",
                                                 f"--grasp-episodes {args.grasp_episodes}"] + ["--train"] * args.train
    report = {"command": "python benchmarks/speed_compare.py " + " ".join(flags),
              "profile": before.profile, "setting": before.policy.setting, "after_overrides": overrides,
              "host": cpu() | {"python": platform.python_version()}}
    for key, values in (("env_step_rewards15", steps), ("learner_update_rewards15", updates)):
        b, a = statistics.median(values["before"]), statistics.median(values["after"])
        report[key] = {"before_ms": round(b, 2), "after_ms": round(a, 2), "ratio": ratio(b, a), "rounds": args.rounds}
    if args.grasp_episodes:
        grasp = {name: grasp_on_validation(p, settings, args.grasp_episodes) for name, (p, settings) in configs.items()}
        low, high = grasp["before"]["gt_success_ci95"]
        grasp["holds"] = bool(low <= grasp["after"]["gt_success_rate"] <= high)
        grasp["seeds"] = f"ablation.validation_seed + k, k < {args.grasp_episodes}"
        report["grasp_validation"] = grasp
        print(f"grasp on {args.grasp_episodes} validation resets: GT {grasp['before']['gt_success_rate']:.3f} -> "
              f"{grasp['after']['gt_success_rate']:.3f} (holds: {grasp['holds']})", flush=True)
    if args.train:
        runs = {}
        for name, (p, settings) in configs.items():
            spec = dataclasses.replace(TrainSpec.from_params(p, "ddpg", "rewards15", 0), timesteps=PAPER_TIMESTEPS)
            runs[name] = timed_full_run(spec, settings, resources, p.seed)
            print(f"10k training {name}: {runs[name]['seconds']} s", flush=True)
        report["train_rewards15_10k"] = {"before_s": runs["before"]["seconds"], "after_s": runs["after"]["seconds"],
                                         "ratio": ratio(runs["before"]["seconds"], runs["after"]["seconds"]),
                                         "runs": runs}
    for key in ("env_step_rewards15", "learner_update_rewards15"):
        print(f"{key}: {report[key]['before_ms']} -> {report[key]['after_ms']} ms (x{report[key]['ratio']})")
    write_json(args.out, report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

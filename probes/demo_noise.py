"""How often the noisy grasp demonstrations succeed: the demonstrations' cycle (``policy.demonstrations``
of a lever setting, repeated until the episode ends) with N(0, sigma) noise on every command, on
validation resets (seeds ``ablation.validation_seed + k``). Counts predicted successes (the reward model
ended the episode: only those are cloned), GT successes, and how many attempts (cycles) each success took.

    python probes/demo_noise.py --setting demos_aimed_clipped --sigmas 0.1 0.05 0.03 0 [--episodes 40]

``--physics-hz`` / ``--solver-iterations`` replace ``scene.physics_hz`` / ``scene.solver_iterations`` in the
policy env only (a probe of cheaper physics: the reward model stays the one trained on the params' scene).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np
from pydantic import ValidationError


from _shared import ROOT, load_params
from pepperlift.config.scene import SceneConfig  # noqa: E402
from pepperlift.rl.demonstrations import grasp_cycle, noisy_commands  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402


def play(env, cycle: np.ndarray, sigma: float, seed: int, rng: np.random.Generator) -> dict:
    """One noisy demonstration episode from ``env.reset(seed=seed)``."""
    env.reset(seed=seed)
    gt = False
    for step in range(1, 10_000):
        _, _, terminated, truncated, info = env.step(noisy_commands(cycle, np.array([step - 1]), sigma, rng)[0])
        gt = gt or bool(info["is_success"])
        if terminated or truncated:
            return {"length": step, "predicted": bool(terminated), "gt": bool(info["is_success"]), "gt_any": gt}
    raise AssertionError("the env never truncated")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", required=True)
    parser.add_argument("--sigmas", type=float, nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--physics-hz", type=int, help="replaces scene.physics_hz in the env")
    parser.add_argument("--solver-iterations", type=int, help="replaces scene.solver_iterations in the env")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if any(sigma < 0 for sigma in args.sigmas):
        parser.error(f"--sigmas must be >= 0, got {args.sigmas}")
    params = load_params(then=lambda base: grid_params(base, args.setting))
    physics = {key: value for key, value in (("physics_hz", args.physics_hz),
                                             ("solver_iterations", args.solver_iterations)) if value is not None}
    try:
        scene = SceneConfig.model_validate({**params.scene.model_dump(), **physics})
    except ValidationError as error:
        parser.error(f"--physics-hz / --solver-iterations: {error.errors()[0]['msg']} (got {physics})")
    params = params.model_copy(update={"scene": scene})
    d = params.policy.demonstrations
    cycle = np.asarray(grasp_cycle(params.demo, params.arm, d.aim, params.env.action_margin), dtype=np.float64)
    env = make(EnvSettings.from_params(params, ROOT / "models" / "reward"))
    rows = []
    try:
        for sigma in args.sigmas:
            rng = np.random.default_rng([0, 8_000_001])
            start = time.perf_counter()
            played = [play(env, cycle, sigma, params.ablation.validation_seed + k, rng) for k in range(args.episodes)]
            attempts = Counter(-(-p["length"] // len(cycle)) for p in played if p["predicted"])
            row = {"sigma": sigma, "episodes": args.episodes,
                   "predicted_successes": sum(p["predicted"] for p in played),
                   "gt_successes": sum(p["gt"] for p in played),
                   "gt_lift_at_any_step": sum(p["gt_any"] for p in played),
                   "attempts_of_predicted_successes": dict(sorted(attempts.items())),
                   "steps": sum(p["length"] for p in played), "seconds": round(time.perf_counter() - start, 1)}
            rows.append(row)
            print(row, flush=True)
    finally:
        env.close()
    suffix = "".join(f"-{key}{value}" for key, value in physics.items())
    write_json(ROOT / "metrics" / "demo_noise" / f"{args.setting}{suffix}.json",
               {"setting": args.setting, "validation_seed": params.ablation.validation_seed, "cycle": cycle.tolist(),
                "physics_hz": scene.physics_hz, "solver_iterations": scene.solver_iterations, "rows": rows})


if __name__ == "__main__":
    main()

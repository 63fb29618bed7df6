"""Stage reward_curve: the exported reward along a scripted approach-grasp-lift episode.

Writes reports/reward/scripted_episode.csv (frame, phase, reward, ground truth) for dvc plots
and reports/reward/scripted_episode.png (the frames, each captioned with its reward).
"""

from __future__ import annotations

import argparse

import numpy as np

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.sim.demo import filmstrip, run_grab_and_lift
from pepperlift.core.io import atomic_write_bytes, csv_bytes, write_png
from pepperlift.reward.model import RewardModel
from pepperlift.sim.scene import GrabLiftScene


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params()
    exit_cleanly_on_sigterm()
    model = RewardModel(ROOT / "models" / "reward", params.reward.runtime, params.reward.threads)
    with GrabLiftScene(params.scene, params.camera, params.arm, params.grasp) as scene:
        demo = params.demo.model_copy(update={"frames_per_phase": params.reward.curve_frames_per_phase})
        frames = run_grab_and_lift(scene, demo, np.random.default_rng(params.seed))
    rewards = model(np.stack([frame.image for frame in frames]))
    # log10 shows the rise before the lift, where the probability is still far below 0.01.
    rows = [[i, f.phase, f"{r:.3e}", f"{np.log10(max(float(r), 1e-30)):.3f}", int(f.success)]
            for i, (f, r) in enumerate(zip(frames, rewards))]
    out = ROOT / "reports" / "reward"
    with all_or_nothing([], [out / "scripted_episode.csv", out / "scripted_episode.png"]):
        atomic_write_bytes(out / "scripted_episode.csv",
                           csv_bytes(["frame", "phase", "reward", "log10_reward", "ground_truth"], rows))
        write_png(out / "scripted_episode.png", filmstrip(frames, columns=params.reward.curve_frames_per_phase,
                                                                     extra=[f"r={r:.1e}" for r in rewards]))
    print("reward per frame:", " ".join(f"{r:.1e}" for r in rewards))


if __name__ == "__main__":
    main()

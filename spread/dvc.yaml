# The cube-spread study of issue "What the state and RL add": `dvc repro spread/dvc.yaml` (after the main
# pipeline has built models/reward and models/representations). One policy per (spread, algorithm,
# representation, seed) in params.yaml's `spread` section, trained with the grid's lever setting while each cube
# lies up to the spread sideways of its place, tested on the test episodes; the scripted demonstrator open loop and
# aimed at the cube on the same episodes; then metrics/spread.json, reports/spread.md and its plot.
# The smallest spread (0.01, today's scene) is the study of every state at one budget and three seeds.
vars:
  - ../params.yaml:spread,policy
stages:
  spread_cell:
    matrix:
      spread: ${spread.spreads}
      algo: ${spread.algorithms}
      representation: ${spread.representations}
      seed: ${spread.seeds}
    wdir: ..
    cmd: python stages/spread_cell.py --spread ${item.spread} --algo ${item.algo} --representation ${item.representation} --seed ${item.seed}
    deps:
      - stages/spread_cell.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/host.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/stats.py
      - pepperlift/core/timing.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/rl/demonstrations.py
      - pepperlift/rl/env.py
      - pepperlift/rl/evaluation.py
      - pepperlift/rl/learners.py
      - pepperlift/rl/policies.py
      - pepperlift/rl/representations.py
      - pepperlift/rl/selection.py
      - pepperlift/rl/spec.py
      - pepperlift/rl/storage.py
      - pepperlift/rl/training.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
      - models/reward
      - models/representations/${item.representation}
    params:
      - scene
      - camera
      - arm
      - grasp
      - demo
      - env
      - reward.runtime
      - evaluation.seed
      - spread.setting
      - policy.hyperparameters
      - policy.demonstrations
      - policy.selection
      - policy.n_envs
      - policy.replay_buffer_gb
      - policy.torch_threads
      - policy.device
      - spread.timesteps
      - spread.episodes
      - spread.validation_episodes
      - spread.track_cube
      - ablation.validation_seed
      - ablation.settings.${spread.setting}
    # Plain outputs, not `metrics:`: `dvc metrics show` stays the main pipeline's (read these with
    # `dvc metrics show metrics/spread.json` or reports/spread.md).
    outs:
      - models/spread/${item.spread}-${item.algo}-${item.representation}-s${item.seed}
      - metrics/spread/${item.spread}-${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
      - metrics/timing/spread/${item.spread}-${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false

  spread_scripted:
    matrix:
      spread: ${spread.spreads}
    wdir: ..
    cmd: python stages/spread_scripted.py --spread ${item.spread}
    deps:
      - stages/spread_scripted.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/host.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/stats.py
      - pepperlift/core/timing.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/rl/demonstrations.py
      - pepperlift/rl/env.py
      - pepperlift/rl/evaluation.py
      - pepperlift/rl/representations.py
      - pepperlift/rl/spec.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
      - models/reward
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - demo
      - env
      - reward.runtime
      - evaluation.seed
      - spread.setting
      - policy.demonstrations
      - spread.episodes
      - ablation.settings.${spread.setting}
    outs:
      - metrics/spread_scripted/${item.spread}.json:
          cache: false
      - metrics/timing/spread_scripted/${item.spread}.json:
          cache: false

  spread_report:
    wdir: ..
    cmd: python stages/spread_report.py
    deps:
      - stages/spread_report.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/sheets.py
      - pepperlift/core/stats.py
      - pepperlift/reporting/controls.py
      - pepperlift/reporting/report.py
      - pepperlift/reporting/spread.py
      - metrics/spread
      - metrics/spread_scripted
    params:
      - spread
      - spread.setting
    outs:
      - metrics/spread.json:
          cache: false
      - reports/spread.md:
          cache: false
      - reports/spread/gt_success_by_spread.png:
          cache: false

# The lever study of issue "Policies that really lift the cube": `dvc repro ablation/dvc.yaml`
# (after the main pipeline has built models/reward). One rewards15 policy per
# (setting, algorithm, seed) in params.yaml's `ablation` section, scored on validation episodes;
# then metrics/ablation.json and reports/ablation.md (winner chosen on validation, never test).
vars:
  - ../params.yaml:ablation
  - revalidation.yaml
stages:
  ablation_cell:
    matrix:
      setting: ${ablation.run}
      algo: ${ablation.algorithms}
      seed: ${ablation.seeds}
    wdir: ..
    cmd: python stages/ablation_cell.py --setting ${item.setting} --algo ${item.algo} --seed ${item.seed}
    deps:
      - stages/ablation_cell.py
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
      - models/representations/rewards15
    params:
      - scene
      - camera
      - arm
      - grasp
      - env
      - reward.runtime
      - policy.hyperparameters
      - policy.demonstrations
      - policy.selection
      - policy.n_envs
      - policy.replay_buffer_gb
      - policy.torch_threads
      - policy.device
      - ablation.representation
      - ablation.timesteps
      - ablation.validation_seed
      - ablation.validation_episodes
      - ablation.settings.${item.setting}
    # Plain outputs, not `metrics:`: `dvc metrics show` stays the main pipeline's until the study has run
    # (read these with `dvc metrics show metrics/ablation.json` or reports/ablation.md).
    outs:
      - models/ablation/${item.setting}-${item.algo}-rewards15-s${item.seed}
      - metrics/ablation/${item.setting}-${item.algo}-rewards15-s${item.seed}.json:
          cache: false
      - metrics/timing/ablation/${item.setting}-${item.algo}-rewards15-s${item.seed}.json:
          cache: false

  # More validation episodes for the actors some settings' cells kept (ablation/revalidation.yaml), without
  # retraining: the report uses them in place of the cells' own 30.
  ablation_revalidate:
    matrix:
      setting: ${revalidation.settings}
      algo: ${ablation.algorithms}
      seed: ${ablation.seeds}
    wdir: ..
    cmd: python stages/ablation_revalidate.py --setting ${item.setting} --algo ${item.algo} --seed ${item.seed}
    deps:
      - stages/ablation_revalidate.py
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
      - pepperlift/core/sheets.py
      - pepperlift/core/stats.py
      - pepperlift/core/timing.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
      - pepperlift/reporting/ablation.py
      - pepperlift/reporting/controls.py
      - pepperlift/reporting/report.py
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
      - models/representations/rewards15
      - models/ablation/${item.setting}-${item.algo}-rewards15-s${item.seed}
      - metrics/ablation/${item.setting}-${item.algo}-rewards15-s${item.seed}.json
    params:
      - scene
      - camera
      - arm
      - grasp
      - env
      - reward.runtime
      - ablation.representation
      - ablation.run
      - ablation.validation_seed
      - ablation.validation_episodes
      - ablation.settings.${item.setting}
      - ablation/revalidation.yaml:
          - revalidation.episodes
          - revalidation.settings
    outs:
      - metrics/ablation_revalidation/${item.setting}-${item.algo}-rewards15-s${item.seed}.json:
          cache: false
      - metrics/timing/ablation_revalidation/${item.setting}-${item.algo}-rewards15-s${item.seed}.json:
          cache: false

  ablation_report:
    wdir: ..
    cmd: python stages/ablation_report.py
    deps:
      - stages/ablation_report.py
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
      - pepperlift/reporting/ablation.py
      - pepperlift/reporting/controls.py
      - pepperlift/reporting/report.py
      - metrics/ablation
      - metrics/ablation_revalidation
      - models/reward
    params:
      - ablation
      - policy.setting
      - ablation/revalidation.yaml:
          - revalidation
    outs:
      - metrics/ablation.json:
          cache: false
      - reports/ablation.md:
          cache: false

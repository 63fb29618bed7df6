# The pipeline. Each stage lists exactly the params and code it depends on: its script and every module of
# pepperlift/ and stages/ that the script imports, directly or not (tests/test_dvc_deps.py derives that
# list from the imports and fails when a dep is missing).
# Small results (metrics/, reports/) are cache: false and committed to git; big ones live in the DVC cache.
# Wall-clock figures and the host they were measured on go to metrics/timing/ (pepperlift.core.host.TIMING_DIR), the
# only outputs that change on a rerun of the same inputs.
stages:
  grasp_demo:
    cmd: python stages/grasp_demo.py
    deps:
      - stages/grasp_demo.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/host.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/sheets.py
      - pepperlift/sim/demo.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - demo
    outs:
      - reports/grasp_filmstrip.png:
          cache: false
      - reports/grasp_miss_filmstrip.png:
          cache: false
      - metrics/grasp_demo.json:
          cache: false
      - metrics/timing/grasp_demo.json:
          cache: false

  capture:
    cmd: python stages/capture.py
    deps:
      - stages/capture.py
      - stages/common.py
      - pepperlift/capture/sessions.py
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
      - pepperlift/sim/demo.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - demo
      - capture
    outs:
      - data/capture
      - reports/capture_contact_sheet_session_00.png:
          cache: false
      - metrics/capture.json:
          cache: false
      - metrics/timing/capture.json:
          cache: false

  train_classifier:
    matrix:
      epochs: ${classifier.epochs}
      batch_size: ${classifier.batch_sizes}
    cmd: python stages/train_classifier.py --epochs ${item.epochs} --batch-size ${item.batch_size}
    deps:
      - stages/train_classifier.py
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
      - pepperlift/reward/classifier.py
      - data/capture
    params:
      - seed
      - camera
      - classifier.train_sessions
      - classifier.val_sessions
      - classifier.test_sessions
      - classifier.width
      - classifier.height
      - classifier.learning_rate
    outs:
      - models/classifier/e${item.epochs}-b${item.batch_size}
      - metrics/classifier/e${item.epochs}-b${item.batch_size}.json:
          cache: false
      - metrics/timing/classifier/e${item.epochs}-b${item.batch_size}.json:
          cache: false
      # dvclive's summary beside the curves (as train_policy declares its own).
      - reports/classifier/e${item.epochs}-b${item.batch_size}/metrics.json:
          cache: false
    plots:
      - reports/classifier/e${item.epochs}-b${item.batch_size}/plots/metrics:
          cache: false
          x: step

  mine_examples:
    cmd: python stages/mine_examples.py
    deps:
      - stages/mine_examples.py
      - stages/common.py
      - pepperlift/capture/mining.py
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
      - pepperlift/core/timing.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
      - models/classifier
      - metrics/classifier
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - classifier
      - mining.episodes
      - mining.steps
      - mining.exploit
      - mining.sigma
      - mining.min_probability
      - mining.workers
    outs:
      - data/mined
      - metrics/mining.json:
          cache: false
      - metrics/timing/mining.json:
          cache: false

  retrain_classifier:
    cmd: python stages/retrain_classifier.py
    deps:
      - stages/retrain_classifier.py
      - stages/common.py
      - pepperlift/capture/mining.py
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
      - pepperlift/core/timing.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
      - data/capture
      - data/mined
      - models/classifier
      - metrics/classifier
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - classifier
      - mining
    outs:
      - models/classifier_round2
      - metrics/classifier_round2.json:
          cache: false
      - metrics/timing/classifier_round2.json:
          cache: false

  export_reward:
    cmd: python stages/export_reward.py
    deps:
      - stages/export_reward.py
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
      - pepperlift/core/timing.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - data/capture
      - models/classifier_round2
      - metrics/classifier
      - metrics/classifier_round2.json
    params:
      - camera
      - classifier
      - reward.runtime
      - reward.threads
      - reward.latency_repeats
    outs:
      - models/reward
      - metrics/reward_model.json:
          cache: false
      - metrics/timing/reward_model.json:
          cache: false
    metrics:
      - metrics/headline_reward_model.json:
          cache: false
    plots:
      - reports/reward/test_confusion.csv:
          cache: false
          template: confusion
          x: predicted
          y: actual
      - reports/reward/configs.csv:
          cache: false
          template: bar_horizontal
          x: val_accuracy
          y: config

  reward_curve:
    cmd: python stages/reward_curve.py
    deps:
      - stages/reward_curve.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/sheets.py
      - pepperlift/core/timing.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/sim/demo.py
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
      - reward.runtime
      - reward.threads
      - reward.curve_frames_per_phase
    plots:
      - reports/reward/scripted_episode.csv:
          cache: false
          x: frame
          y: log10_reward
    outs:
      - reports/reward/scripted_episode.png:
          cache: false

  prepare_representation:
    matrix:
      representation: ${policy.representations}
    cmd: python stages/prepare_representation.py --name ${item.representation}
    deps:
      - stages/prepare_representation.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
      - pepperlift/rl/representations.py
      - data/capture
    params:
      - seed
      - camera
      - classifier.train_sessions
      - representations
    outs:
      - models/representations/${item.representation}

  # The policy grid: algorithms x representations x policy.seeds, each cell trained with the lever setting
  # ablation.settings[policy.setting] merged over arm, env and policy (pepperlift.rl.spec.grid_params).
  train_policy: &train_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.representations}
      seed: ${policy.seeds}
    cmd: python stages/train_policy.py --algo ${item.algo} --representation ${item.representation} --seed ${item.seed}
    deps:
      - stages/train_policy.py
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
      - env
      - reward.runtime
      - policy.timesteps.${item.representation}
      - policy.hyperparameters
      - policy.demonstrations
      - policy.selection
      - policy.n_envs
      - policy.replay_buffer_gb
      - policy.torch_threads
      - policy.device
      - policy.setting
      - ablation.settings.${policy.setting}
    outs:
      - models/policies/${item.algo}-${item.representation}-s${item.seed}
      - metrics/policies/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
      - metrics/timing/policies/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
      # dvclive's summary beside the curves: declared, so that a stage run elsewhere (grid run) brings it back
      # too, and the report's reports/policies dep is the same wherever the cells trained.
      - reports/policies/${item.algo}-${item.representation}-s${item.seed}/metrics.json:
          cache: false
    plots:
      - reports/policies/${item.algo}-${item.representation}-s${item.seed}/plots/metrics:
          cache: false
          x: step

  # The extra seeds of some representations (policy.extra_seeds): the same stage, another matrix.
  train_policy_extra_seeds:
    <<: *train_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.extra_seeds.representations}
      seed: ${policy.extra_seeds.seeds}

  evaluate_policy: &evaluate_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.representations}
      seed: ${policy.seeds}
    cmd: python stages/evaluate_policy.py --algo ${item.algo} --representation ${item.representation} --seed ${item.seed}
    deps:
      - stages/evaluate_policy.py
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
      - models/policies/${item.algo}-${item.representation}-s${item.seed}
    params:
      - scene
      - camera
      - arm
      - grasp
      - env
      - reward.runtime
      - policy.timesteps.${item.representation}
      - policy.hyperparameters
      - policy.demonstrations
      - policy.selection
      - policy.torch_threads
      - policy.setting
      - ablation.settings.${policy.setting}
      - evaluation.timesteps
      - evaluation.seed
      - evaluation.min_episodes.${item.representation}
    outs:
      - metrics/eval/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
      - metrics/timing/eval/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
    plots:
      - reports/eval/${item.algo}-${item.representation}-s${item.seed}.csv:
          cache: false
          x: episode
          y: reward

  evaluate_policy_extra_seeds:
    <<: *evaluate_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.extra_seeds.representations}
      seed: ${policy.extra_seeds.seeds}

  # Each filmed representation's cells (evaluation.filmstrip_representations; the extra seeds too) replay their
  # first GT-successful and first failed test episode into reports/filmstrips/<cell>/ (committed, cache: false).
  film_policy: &film_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${evaluation.filmstrip_representations}
      seed: ${policy.seeds}
    cmd: python stages/film_policy.py --algo ${item.algo} --representation ${item.representation} --seed ${item.seed}
    deps:
      - stages/film_policy.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/sheets.py
      - pepperlift/core/stats.py
      - pepperlift/core/timing.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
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
      - models/representations/${item.representation}
      - models/policies/${item.algo}-${item.representation}-s${item.seed}
      - reports/eval/${item.algo}-${item.representation}-s${item.seed}.csv
    params:
      - scene
      - camera
      - arm
      - grasp
      - env
      - reward.runtime
      - policy.torch_threads
      - policy.setting
      - ablation.settings.${policy.setting}
      - evaluation.filmstrip_columns
    outs:
      - reports/filmstrips/${item.algo}-${item.representation}-s${item.seed}:
          cache: false

  film_policy_extra_seeds:
    <<: *film_policy
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.extra_seeds.representations}
      seed: ${policy.extra_seeds.seeds}

  # The scripted demonstrator on the test episodes: the control beside every cell (Table 1's "scripted").
  evaluate_scripted:
    cmd: python stages/evaluate_scripted.py
    deps:
      - stages/evaluate_scripted.py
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
      - policy.demonstrations
      - policy.setting
      - ablation.settings.${policy.setting}
      - evaluation.timesteps
      - evaluation.seed
      - evaluation.min_episodes
    outs:
      - metrics/scripted.json:
          cache: false
      - metrics/timing/scripted.json:
          cache: false

  # The paper's protocol (policy.paper_protocol: SB3 defaults) beside some cells, at their budget, on their test
  # episodes: the paper_protocol control of the report (an empty policy.paper_protocol.representations = none).
  paper_protocol:
    matrix:
      algo: ${policy.algorithms}
      representation: ${policy.paper_protocol.representations}
      seed: ${policy.paper_protocol.seeds}
    cmd: python stages/paper_protocol.py --algo ${item.algo} --representation ${item.representation} --seed ${item.seed}
    deps:
      - stages/paper_protocol.py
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
      - env
      - reward.runtime
      - policy.timesteps.${item.representation}
      - policy.hyperparameters
      - policy.demonstrations
      - policy.selection
      - policy.n_envs
      - policy.replay_buffer_gb
      - policy.torch_threads
      - policy.device
      - policy.paper_protocol
      - ablation.settings.${policy.paper_protocol.setting}
      - evaluation.timesteps
      - evaluation.seed
      - evaluation.min_episodes.${item.representation}
    outs:
      - models/paper_protocol/${item.algo}-${item.representation}-s${item.seed}
      - metrics/eval/paper_protocol/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
      - metrics/timing/eval/paper_protocol/${item.algo}-${item.representation}-s${item.seed}.json:
          cache: false
    plots:
      - reports/eval/paper_protocol/${item.algo}-${item.representation}-s${item.seed}.csv:
          cache: false
          x: episode
          y: reward

  report:
    cmd: python stages/report.py
    deps:
      - stages/report.py
      - stages/common.py
      - pepperlift/config/base.py
      - pepperlift/config/learning.py
      - pepperlift/config/params.py
      - pepperlift/config/scene.py
      - pepperlift/core/artifacts.py
      - pepperlift/core/dataset.py
      - pepperlift/core/io.py
      - pepperlift/core/joints.py
      - pepperlift/core/numerics.py
      - pepperlift/core/sheets.py
      - pepperlift/core/stats.py
      - pepperlift/core/timing.py
      - pepperlift/features/encoders.py
      - pepperlift/features/pca.py
      - pepperlift/reporting/controls.py
      - pepperlift/reporting/report.py
      - pepperlift/reward/classifier.py
      - pepperlift/reward/model.py
      - pepperlift/rl/demonstrations.py
      - pepperlift/rl/env.py
      - pepperlift/rl/representations.py
      - pepperlift/rl/spec.py
      - pepperlift/sim/meshes.py
      - pepperlift/sim/robot.py
      - pepperlift/sim/scene.py
      - pepperlift/sim/task.py
      - pepperlift/sim/world.py
      - pepperlift/sim/assets
      - models/reward
      - metrics/eval
      - metrics/scripted.json
      - reports/eval
      - reports/policies
    params:
      - profile
      - scene
      - camera
      - arm
      - grasp
      - env
      - reward.runtime
      - policy
      - ablation.settings.${policy.setting}
      - evaluation
    outs:
      - reports/results.md:
          cache: false
      - metrics/results.json:
          cache: false
    # The headline `dvc metrics show` prints: one small flat file per (algorithm, representation), best of seeds.
    metrics:
      - metrics/headline:
          cache: false
    plots:
      - reports/results/success_by_representation.csv:
          cache: false
          template: bar_horizontal
          x: avg_task_success_pct
          y: representation
      - reports/results/training_curves.png:
          cache: false
      - reports/results/test_curves.png:
          cache: false
      - reports/results/success_by_representation.png:
          cache: false

# Every other JSON under metrics/ (capture, classifiers, training, evaluations, results.json, benchmarks)
# is a plain output: `dvc metrics show metrics/results.json` (or any file, or `-R metrics/eval`) reads it.

# The default profile: what `dvc repro` runs (the complete pipeline in <= 2 h on 2 cores).
# params.yaml is generated from this file (+ an override profile) by `python stages/use_profile.py NAME`.
profile: default
seed: 2021

scene:
  physics_hz: 240          # PyBullet fixed time step = 1/240 s
  solver_iterations: 50
  table_xy: [0.5, 0.0]     # table centre; its top is 0.70 m above the floor
  cubes:                   # nominal cube centres (world x, y in m; Pepper at the origin facing +x)
    - {name: red, xy: [0.33, -0.17], rgba: [0.85, 0.1, 0.1, 1.0]}
    - {name: blue, xy: [0.42, 0.06], rgba: [0.1, 0.3, 0.85, 1.0]}
  cube_jitter_xy: 0.01     # +- m, uniform, per episode
  cube_jitter_yaw: 0.2     # +- rad, uniform, per episode
  head_pitch: 0.0          # rad; the mouth camera looks ~40 deg down at this pitch
  head_yaw: -0.15          # rad; turned slightly towards the right hand
  settle_steps: 24         # physics steps after each reset (cubes come to rest)
  arm_only_collisions: true
  # Legs, head, left arm and hand, wheels, right elbow/wrist yaw: fixed in a derived URDF at their
  # held angles (StandZero, or head_*/elbow_yaw/wrist_yaw). Same grasp, about 2x faster physics.
  fixed_unused_joints: true

camera:                    # Pepper's bottom (mouth) camera, K_QVGA
  width: 320
  height: 240

arm:
  ranges:                  # command -1 -> first value, +1 -> second (rad; RHand: opening, 0.02 = closed)
    RShoulderPitch: [-0.2, 1.2]
    RElbowRoll: [0.00872665, 1.2]
    RHand: [0.02, 0.98]
    RShoulderRoll: [-0.8, -0.00872665]
  home: {RShoulderPitch: 0.3, RElbowRoll: 0.00872665, RHand: 0.98, RShoulderRoll: -0.00872665}
  joint_speed: 1.0         # rad/s, constant (capped by each joint's own limit)
  hand_speed: 6.0          # rad/s of the finger joints that RHand drives
  action_duration: 0.1     # simulated seconds per action (action_mode incremental)
  action_mode: incremental # incremental: move towards the target for action_duration; reach: until there
  max_action_duration: 1.0 # reach: at most this many simulated seconds per action
  elbow_yaw: 0.0
  wrist_yaw: 0.0
  hand_friction: 1.5

grasp:                     # ground-truth success = a cube held by the right hand and lifted
  lift_height: 0.05        # cube bottom at least this far above the table top (m)
  min_hand_contacts: 4
  min_hand_links: 2

demo:                      # scripted grab-and-lift (python -m pepperlift.sim.demo / stage grasp_demo)
  cube: red
  open_hand: 0.98
  closed_hand: 0.02
  pre_grasp_pitch: 0.3
  grasp_pitch: 0.5
  lift_pitch: 0.1
  shoulder_roll: -0.00872665
  elbow_roll: 0.00872665
  miss_roll_offset: -0.35
  phase_steps: 120
  frames_per_phase: 2
  trials: 10               # seeded repeats (seed, seed+1, ...) for the success rate in metrics

capture:                   # the labelled dataset (stage capture -> data/capture)
  sessions: 10
  success_per_session: 200
  failure_per_session: 440
  workers: 2               # one process per session at a time
  session_offset: {RShoulderPitch: 0.15, RElbowRoll: 0.15, RShoulderRoll: 0.15}
  hold_ranges:             # poses visited while holding a cube (before the session offset)
    RShoulderPitch: [-0.25, 0.3]
    RElbowRoll: [0.3, 1.0]
    RShoulderRoll: [-0.6, -0.15]
  hold_frames_per_grasp: 40
  hold_move_steps: 24
  hard_frames_per_grasp: 4 # frames while approaching, closing on, and dropping the cube
  random_frames_per_episode: 20
  near_cube_fraction: 0.3
  moved_cube_fraction: 0.25
  rollout_fraction: 0.3    # random episodes that roll out random reach actions (cubes pushed, knocked off)
  max_penetration: 0.004
  visible_pixels: 150       # of the held cube in a success frame (at 320x240)
  max_episodes: 2000
  sheet_samples: 48

classifier:                # the reward classifier (TensorFlow tutorial CNN), split by session 8/1/1
  train_sessions: [0, 1, 2, 3, 4, 5, 6, 7]
  val_sessions: [8]
  test_sessions: [9]
  width: 160               # the paper predicts rewards from 160x120 images
  height: 120
  epochs: [3, 6]           # grid: 2 x 3 = 6 configurations, chosen on validation accuracy
  batch_sizes: [16, 32, 64]
  learning_rate: 0.001

reward:                    # how the exported reward model runs inside the environment
  runtime: onnx            # onnx (ONNX Runtime, fp32) or keras
  threads: 2
  latency_repeats: 300
  curve_frames_per_phase: 6  # reward_curve: frames per phase of the scripted episode

mining:                    # second classifier round (VICE-style hard examples; stage mine_examples)
  episodes: 300            # search episodes with the round-1 reward model; 0 = the paper's single round
  steps: 20                # reach actions per episode (random, or a step from the episode's best command)
  exploit: 0.5             # probability of stepping from the best-scored command (what a policy's optimiser does)
  sigma: 0.15              # that step's std, in normalised command units
  min_probability: 0.1     # frames the round-1 model scores >= this are kept, labelled by ground truth
  workers: 2
  audit_episodes: 60       # fresh search episodes against each round, to count what still fools it

env:                       # the Gymnasium env PepperGrabLift-v0
  max_episode_steps: 50    # the paper: no grasp after 50 actions = failure, new episode
  success_threshold: 0.9   # episode terminates when the predicted success reaches this
  reward_camera: [160, 120] # the mouth camera renders the reward frame at the classifier's input size
  reward_temperature: 1.0  # reward = softmax(logits / T)[success]; 1 = the classifier's probability (paper)
  success_bootstrap: false # true: a predicted success ends the episode as truncated (value bootstrapped)
  reward_history_pad: 0.0  # rewards15 starts filled with this (paper: unsaid); 0.5 shows the step count at T 1
  action_margin: 0.0       # the arm gets clip((1 + m) action, -1, 1): bounds reachable by a tanh actor; 0 = the paper

representations:           # resources of the state representations (stage prepare_representation)
  pca:                     # pca50: fitted on classifier.train_sessions only
    width: 160
    height: 120
    max_images: 6000
  embedding:               # embeddings: ImageNet-pretrained encoder (the paper: Keras ResNet50, 2048-d)
    backbone: efficientnet_lite0   # weights ship in a PyPI wheel; or resnet50 + a local weights file
    resnet50_weights: null
    width: 160
    height: 120

policy:                    # SB3 DDPG/TD3 grid: algorithm x representation x seed
  algorithms: [ddpg, td3]
  representations: [pixels_320x240, pixels_160x120, pixels_80x60, embeddings, pca50, rewards15,
                    pca50_rewards15]  # the seventh: image + reward, the paper's future work
  seeds: [0]
  extra_seeds:             # the reward state, the paper's idea, gets the paper's five runs (its best policy is the
    representations: [rewards15]  # best of five; we report the mean and spread beside it)
    seeds: [1, 2, 3, 4]
  setting: demos           # the lever setting (ablation.settings) every cell trains with: the one that lifts,
                           # chosen on validation (reports/ablation.md); sb3_defaults = the paper protocol
  timesteps:               # the paper: 10000 for every cell; smaller budgets are marked in every report
    pixels_320x240: 120    # pixel learners: ~10 s (320x240), 1.7 s, 0.25 s per update on 2 cores
    pixels_160x120: 200
    pixels_80x60: 600
    embeddings: 2500       # cut so the profile keeps its 2 h target with rewards15 at 10000 x 5 seeds
    pca50: 2500
    rewards15: 10000       # the paper's budget
    pca50_rewards15: 2500  # as pca50 (spread/dvc.yaml trains every state at 10 000)
  hyperparameters: {}      # overrides of SB3's defaults; {} = SB3 defaults (the paper protocol)
  n_envs: 2                # environments in parallel processes (gradient_steps=-1 keeps 1 update/transition)
  replay_buffer_gb: 4      # cap of each replay buffer (the one allowed deviation, for image observations)
  torch_threads: 2
  device: cpu              # learners' torch device: cpu | auto (a GPU if the stage sees one) | cuda
  demonstrations:          # learning from scripted grasp demonstrations (pepperlift/rl/demonstrations.py)
    episodes: 0            # noisy demonstrations into the replay buffer (in the budget); 0 = off (paper)
    sigma: 0.1             # noise on each demonstrated command (normalised units)
    bc_steps: 2000         # behaviour cloning of the reward-model-successful demonstrations, before training
    critic_steps: 2000     # critic fitted to the buffer with the actor frozen, before training
    bc_weight: 1.0         # cloning loss added after every actor update during training
    per_representation: {} # smaller episodes / bc_steps / critic_steps for some representations
  selection:               # keep the checkpoint the reward model ended most test-like episodes of (SB3 EvalCallback-style)
    every: 0               # training steps between scored checkpoints (and the last one); 0 = off (paper: last actor)
    episodes: 20           # deterministic episodes per checkpoint
    seed: 300000           # their resets: seed + k (neither the test nor the validation seeds)
  paper_protocol:          # the paper's protocol beside some cells: Table 1's paper_protocol control (stage paper_protocol)
    setting: sb3_defaults  # the lever setting they train with (sb3_defaults: SB3's defaults, no demonstrations)
    representations: [rewards15]  # at the grid's budget, on the grid's test episodes; [] = off
    seeds: [0, 1, 2]

evaluation:                # deterministic actions in fresh episodes seeded evaluation.seed + k
  timesteps: 500           # the paper: 10000
  min_episodes:            # and at least this many episodes per policy (GT success known to +- 10 % at 100)
    pixels_320x240: 20
    pixels_160x120: 20
    pixels_80x60: 20
    embeddings: 20
    pca50: 20
    rewards15: 100
    pca50_rewards15: 100
  seed: 100000
  filmstrip_representations: [rewards15, pca50, pixels_80x60]
  filmstrip_columns: 6

ablation:                  # the lever study (ablation/dvc.yaml: `dvc repro ablation/dvc.yaml`)
  representation: rewards15
  algorithms: [ddpg, td3]
  seeds: [0, 1, 2]
  timesteps: 10000         # the paper's budget
  validation_seed: 200000  # validation episodes: seeds 200000 + k (test episodes: evaluation.seed + k)
  validation_episodes: 30
  settings:                # name -> overrides merged over these params (sections arm, env, policy)
    sb3_defaults: {}
    noise: {policy: {hyperparameters: {action_noise_sigma: 0.3}}}
    soft_reward_t3:
      arm: {action_mode: reach}
      env: {reward_temperature: 3.0, success_bootstrap: true}
      policy: {hyperparameters: {action_noise_sigma: 0.3}}
    soft_reward_t5:          # a softer reward: the approach to the cube pays 0.07, a random pose 0.01
      arm: {action_mode: reach}
      env: {reward_temperature: 5.0, success_bootstrap: true}
      policy: {hyperparameters: {action_noise_sigma: 0.3}}
    soft_reward_t5_30k:      # the training budget lever: 3 x the paper's 10 000 steps
      arm: {action_mode: reach}
      env: {reward_temperature: 5.0, success_bootstrap: true}
      policy: {hyperparameters: {action_noise_sigma: 0.3}, timesteps: {rewards15: 30000}}
    soft_reward_t5_no_noise: # no action noise: for SAC, which explores by its entropy term
      arm: {action_mode: reach}
      env: {reward_temperature: 5.0, success_bootstrap: true}
    soft_reward_t10:         # softer still: a random pose pays 0.1, the approach 0.2, the hidden lift 0.4
      arm: {action_mode: reach}
      env: {reward_temperature: 10.0, success_bootstrap: true}
      policy: {hyperparameters: {action_noise_sigma: 0.3}}
    soft_reward_t3_delta:
      arm: {action_mode: delta}
      env: {reward_temperature: 3.0, success_bootstrap: true}
      policy: {hyperparameters: {action_noise_sigma: 0.3}}
    demos_nominal:           # learning from 40 scripted grasp demonstrations, their grasp at its nominal aim (the lever that lifts)
      arm: {action_mode: reach}
      env: {reward_history_pad: 0.5}   # at temperature 1 the policy must see which step it is at
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations:
          episodes: 40
          per_representation: &pixel_demo_budgets  # pixel learners: budgets of 120-600 steps and ~0.25-10 s per update
            pixels_320x240: {episodes: 2, bc_steps: 200, critic_steps: 0}
            pixels_160x120: {episodes: 3, bc_steps: 200, critic_steps: 0}
            pixels_80x60: {episodes: 8, bc_steps: 300, critic_steps: 50}
    demos_aimed:             # the same demonstrations, their grasp aimed on validation resets (docs/ablation.md)
      arm:
        action_mode: reach
        ranges: {RShoulderRoll: [-0.35, -0.00872665]}  # 2.3x finer roll per unit of command (the grasp tolerates ~0.01 rad)
      env: {reward_history_pad: 0.5}
      policy: &aimed_policy  # YAML anchors: pepperlift.config.profiles unshares them, params.yaml spells each copy out
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: &aimed_demos
          episodes: 40
          bc_weight: 10.0  # the cloning loss keeps the actor on the grasp (at 1, the critic's pull distorts it)
          aim: {shoulder_roll: -0.02, show_pose: [-0.1, 0.6, -0.3]}  # centred on the jitter; shown to the camera
          per_representation: *pixel_demo_budgets
    demos_aimed_clipped:  # the aimed setting with the show pitch at its range's edge (DDPG's drift clipped)
      arm: &pitch_arm
        action_mode: reach
        ranges:
          RShoulderPitch: [-0.1, 1.2]  # the show pitch -0.1 is command -1: a drift past it is clipped (at -0.2 a third of the lifts go unseen)
          RShoulderRoll: [-0.35, -0.00872665]
      env: {reward_history_pad: 0.5}
      policy: *aimed_policy  # the aimed setting's demonstrations, unchanged
    demos_aimed_clipped_sigma03:  # the same with demonstration noise 0.03: 82 % of the demonstrations succeed, not 55 % (probes/demo_noise.py)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03}  # the aimed demonstrations but for their noise
    demos_aimed_clipped_sigma03_bc30:  # the same with a 3x cloning weight: DDPG's show pitch drifts inward (-0.77, not -1) and hides lifts from the reward model
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, bc_weight: 30.0}
    demos_no_select:  # demos_aimed_clipped_sigma03 with retries aimed elsewhere: the scripted retry at -0.065, then -0.0087, lifts in 195 of 200 validation resets (probes/grasp_aim_scan.py)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: &retry_aim {shoulder_roll: -0.02, show_pose: [-0.1, 0.6, -0.3], retry_rolls: [-0.065, -0.00872665]}}
    demos_no_retry:   # demos_aimed_clipped_sigma03 keeping the checkpoint with the most predicted successes (DDPG's show pose drifts late)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03}
        selection: {every: 2000}
    demos:            # both levers: the default (issue 58 renamed the settings; old names in docs/ablation.md)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim}
        selection: {every: 2000}
    demos_80:         # both levers with 80 demonstrations, not 40: twice the retries and near misses to clone (TD3's best seed at 96 %)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim, episodes: 80}
        selection: {every: 2000}
    demos_sigma01:  # the default with demonstration noise 0.01, not 0.03: a closer copy of the clean grasp, which lifts in 100 of 100 test resets (TD3 at 95 %)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.01, aim: *retry_aim}
        selection: {every: 2000}
    demos_2_updates:  # the default with two gradient steps per env step: TD3 updates its actor every second update (policy_delay 2), so this gives its actor (and its cloning loss) as many updates as DDPG's at one
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1, gradient_steps: 2}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim}
        selection: {every: 2000}
    demos_margin:  # the default with an action margin 0.1: the cycle's at-bound commands at +-0.909, where TD3's tanh actor can reach (and overshoot onto) them
      arm: *pitch_arm
      env: {reward_history_pad: 0.5, action_margin: 0.1}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim}
        selection: {every: 2000}
    demos_interventions:  # the default with the demonstrator taking over each training episode still open after 20 of its 50 steps (HIL-SERL's interventions, the script as the human); those the reward model ends are cloned too
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim, intervene_after: 20}
        selection: {every: 2000}
    demos_mixed_batches:  # the default with half of every learner batch from the demonstrations (RLPD's symmetric sampling), not ~2 % (their share of the buffer)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim, demo_batch_fraction: 0.5}
        selection: {every: 2000}
    demos_layer_norm:     # the default with a LayerNorm after each hidden layer of the critic (RLPD's, HIL-SERL's)
      arm: *pitch_arm
      env: {reward_history_pad: 0.5}
      policy:
        hyperparameters: {action_noise_sigma: 0.1, critic_layer_norm: 1}
        demonstrations: {<<: *aimed_demos, sigma: 0.03, aim: *retry_aim}
        selection: {every: 2000}
    demos_nominal_no_bc:     # demos_nominal without the cloning loss during training (probe: RL forgets the grasp)
      arm: {action_mode: reach}
      env: {reward_history_pad: 0.5}
      policy: {hyperparameters: {action_noise_sigma: 0.1}, demonstrations: {episodes: 40, bc_weight: 0.0}}
  run: [sb3_defaults, demos_nominal, demos_aimed, demos_aimed_clipped,
        demos_aimed_clipped_sigma03, demos_aimed_clipped_sigma03_bc30, demos,
        demos_no_select, demos_no_retry,
        demos_80, demos_sigma01,
        demos_2_updates, demos_margin, demos_interventions, demos_mixed_batches,
        demos_layer_norm]  # the study `dvc repro ablation/dvc.yaml` runs

spread:                    # the cube-spread study (spread/dvc.yaml: `dvc repro spread/dvc.yaml`, after `dvc repro`)
  spreads: [0.01, 0.03, 0.05]  # scene.cube_jitter_y (m): each cube up to this far sideways; x keeps cube_jitter_xy
                           # (the straight arm's fingers end ~1.5 cm past the red cube: no reach further ahead)
  representations: [rewards15, pca50, embeddings, pixels_80x60, pca50_rewards15]  # at one budget: 0.01 is today's scene
  algorithms: [td3]
  seeds: [0, 1, 2]
  timesteps: 10000         # the paper's budget, for every state
  episodes: 100            # test episodes per cell and per control (evaluation.seed + k)
  track_cube: true         # the demonstrator aims at the true cube (a teleoperator who sees the table)
  validation_episodes: 100 # per cell, seeds ablation.validation_seed + k: choose a setting on these, not on the test
  setting: demos           # the lever setting every cell trains with (the grid's; another compares a lever:
                           # dvc exp run -S spread.setting=demos_interventions spread/dvc.yaml)

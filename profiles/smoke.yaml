# Smoke profile: the whole pipeline in minutes (tests and CI). Overrides profiles/default.yaml.
profile: smoke
demo:
  frames_per_phase: 1
  trials: 2
capture:
  sessions: 3
  success_per_session: 6
  failure_per_session: 10
  hold_frames_per_grasp: 3
  random_frames_per_episode: 3
  sheet_samples: 8
classifier:
  train_sessions: [0]
  val_sessions: [1]
  test_sessions: [2]
  epochs: [2]
  batch_sizes: [8, 16]
reward:
  threads: 1
  latency_repeats: 20
  curve_frames_per_phase: 2
mining:
  episodes: 4
  steps: 4
  min_probability: 0.001
  audit_episodes: 2
env:
  max_episode_steps: 25
representations:
  pca:
    max_images: 100
policy:
  setting: sb3_defaults   # the quick path; tests train the demonstrations path directly
  # One pixel size through DVC (the 320x240 and 160x120 cells are the same wrapper at other sizes; each
  # representation's own checks are in tests/test_env.py).
  representations: [pixels_80x60, embeddings, pca50, rewards15]
  torch_threads: 1          # tests run two workers on two cores: one thread each
  extra_seeds: {representations: [], seeds: []}
  paper_protocol: {seeds: [0]}   # the grid's one seed: the control is then the very cell (tested)
  timesteps:                # pixel cells: 10-30 updates after learning_starts (a 320x240 update takes ~1 s)
    pixels_320x240: 60
    pixels_160x120: 60
    pixels_80x60: 80
    embeddings: 120
    pca50: 120
    rewards15: 200           # long enough for the interrupt checks to catch it training
  hyperparameters: {learning_starts: 50, batch_size: 16}
evaluation:
  timesteps: 30
  min_episodes: {pixels_320x240: 1, pixels_160x120: 1, pixels_80x60: 1, embeddings: 1, pca50: 1, rewards15: 2}
  filmstrip_representations: [rewards15]
spread: {spreads: [0.01, 0.03], representations: [rewards15], algorithms: [ddpg], seeds: [0], timesteps: 80,
         episodes: 2, validation_episodes: 2, setting: sb3_defaults}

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
  latency_repeats: 20

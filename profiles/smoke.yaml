# Smoke profile: the whole pipeline in minutes (tests and CI). Overrides profiles/default.yaml.
profile: smoke
demo:
  frames_per_phase: 1
  trials: 2
capture:
  sessions: 2
  success_per_session: 3
  failure_per_session: 5
  hold_frames_per_grasp: 3
  random_frames_per_episode: 3
  sheet_samples: 8

# Smoke profile: the whole pipeline in minutes (tests and CI). Overrides profiles/default.yaml.
profile: smoke
demo:
  frames_per_phase: 1
  trials: 2

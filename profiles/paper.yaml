# Paper profile: the paper's exact protocol (10 sessions x 640 images, 10 000 steps, 5 seeds).
# Overrides profiles/default.yaml; later stages add their paper-protocol values here.
profile: paper
policy:
  setting: sb3_defaults   # SB3 defaults, incremental actions, no demonstrations: the paper protocol
  extra_seeds: {representations: [], seeds: []}
  seeds: [0, 1, 2, 3, 4]
  timesteps:
    pixels_320x240: 10000
    pixels_160x120: 10000
    pixels_80x60: 10000
    embeddings: 10000
    pca50: 10000
    rewards15: 10000
    pca50_rewards15: 10000
spread:
  setting: sb3_defaults    # the spread study with the paper's protocol too
mining:
  episodes: 0              # the paper trains its classifier once
evaluation:
  timesteps: 10000

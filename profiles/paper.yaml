# Paper profile: the paper's exact protocol (10 sessions x 640 images, 10 000 steps, 5 seeds).
# Overrides profiles/default.yaml; later stages add their paper-protocol values here.
profile: paper

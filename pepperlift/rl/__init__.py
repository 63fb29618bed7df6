"""Reinforcement learning: the Gymnasium env (env), the state representations as observation wrappers
(representations), test episodes (evaluation), learning from demonstrations (demonstrations), a grid cell's spec
(spec), its training (training), checkpoint selection (selection) and saved policies (storage). probing holds tools
for probes and tests that no stage imports."""

# More validation episodes for the actors that some settings' cells kept, without retraining them
# (stage ablation_revalidate in ablation/dvc.yaml). Thirty validation episodes per cell cannot tell two
# settings one or two points apart (29 of 30 has a 95 % interval of 83-99 %); the report uses these
# figures in place of the cells' own. The episodes are seeded ablation.validation_seed + k, so a cell's own
# validation episodes are the first of them. Each setting must be in ablation.run (params.yaml).
revalidation:
  episodes: 200
  settings: [demos, demos_margin]

# python -m wbvs_lightning sweep sweeps/feature_dim_group.yaml
# Feature dimension for the group h (the main job's 42 points): 21, 42 and 84 points, each at
# the main job's budget. The paper's MLP h has its own grid (feature_dim.yaml).
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    model.init_args.extractor.init_args.feature_dim: [63, 126, 252]
    seed_everything: [0, 1, 2]

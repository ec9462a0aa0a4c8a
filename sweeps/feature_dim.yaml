# python -m wbvs_lightning sweep sweeps/feature_dim.yaml
# Feature dimension of f for the paper's MLP h (it uses 128); the group h needs a multiple of
# 3 (K points), so its sweep would be another grid.
sweep:
  configs: [sweeps/centering.yaml, sweeps/mlp.yaml]
  grid:
    model.init_args.extractor.init_args.feature_dim: [32, 64, 128, 256]
    seed_everything: [0, 1, 2]

# python -m wbvs_lightning sweep sweeps/feature_dim.yaml
# Feature dimension of f (MLP h; the paper uses 128).
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    model.init_args.extractor.init_args.feature_dim: [32, 64, 128, 256]
    seed_everything: [0, 1, 2]

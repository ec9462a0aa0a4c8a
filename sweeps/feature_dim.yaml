# python -m wbvs_lightning sweep sweeps/feature_dim.yaml --set model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# Feature dimension of f for the paper's MLP h: its {32, 64, 128, 256} rounded to the K 3-D
# points that mlp.yaml reads f as (11, 21, 42, 85). The main job's fit has 126, so at the other
# sizes the extractor's last layer starts fresh and learns while the rest is held.
sweep:
  configs: [sweeps/centering.yaml, sweeps/mlp.yaml]
  grid:
    model.init_args.extractor.init_args.feature_dim: [33, 63, 126, 255]
    seed_everything: [0, 1, 2]

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/transformer.yaml
# h as an exact group action (K x 3 orthonormal point features, closed-form Procrustes
# inference) instead of the paper's MLP. feature_dim must be a multiple of 3: 126 = 42 points.
trainer:
  logger:
    init_args:
      name: group
model:
  init_args:
    extractor:
      init_args:
        feature_dim: 126
    transformer:
      class_path: wbvs_lightning.nets.GroupTransformer
# As a sweep (python -m wbvs_lightning sweep sweeps/transformer.yaml): the paper's MLP h
# against the group action, both with 126-d features.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    model.init_args.transformer: [wbvs_lightning.nets.MLPTransformer, wbvs_lightning.nets.GroupTransformer]
    model.init_args.extractor.init_args.feature_dim: [126]
    seed_everything: [0, 1, 2]

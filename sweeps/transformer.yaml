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

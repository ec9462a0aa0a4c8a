# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/mlp.yaml
# The paper's f and h: ResNet18, 128-d features, the 2-layer MLP h trained with
# L_equi + lambda L_geo, at the 64 px, 2,000-step CPU scale where it was measured not to learn
# (val median 119.4 deg against 119.6 for answering identity; results/training/README.md).
trainer:
  max_steps: 2000
  logger:
    init_args:
      name: mlp
model:
  init_args:
    extractor:
      init_args:
        feature_dim: 128
        backbone: resnet18
        channels_last: false
    transformer:
      class_path: wbvs_lightning.nets.MLPTransformer
    lambda_geo: 1.0
data:
  render:
    image_size: 64

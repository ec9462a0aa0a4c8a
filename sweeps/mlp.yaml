# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/mlp.yaml --model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# The paper's h and loss: the 2-layer MLP h (residual) trained with L_equi + lambda L_geo and
# inferred by descent, on 126-d features (the paper's 128 rounded to 42 points). Its extractor
# starts from a fit of the main job, self-supervised on the same renders, in place of the
# paper's ImageNet weights, which cannot be downloaded here (a machine that can:
# weights=imagenet, backbone=resnet18, embedding=plain); f's output is read as that fit's
# orthonormal points (embedding: points), whose distance under a turn of theta is
# sqrt(8/3) sin(theta / 2), so c = sqrt(8/3) / 2 makes L_geo agree with them at small turns.
# The first 2,000 steps hold the extractor while h learns; then everything trains for 500.
# From random weights the paper's network stays at "identity" (results/training/README.md).
trainer:
  max_steps: 2500
  logger:
    init_args:
      name: mlp
model:
  init_args:
    transformer:
      class_path: wbvs_lightning.nets.MLPTransformer
      init_args:
        hidden_dim: 1024
        embedding: points
    geo_scale: 0.8165
    hold_pretrained_steps: 2000

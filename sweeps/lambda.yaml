# python -m wbvs_lightning sweep sweeps/lambda.yaml --set model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# The paper's lambda ablation (MLP h, L = L_equi + lambda L_geo): lambda 0 leaves the trivial
# solution open (constant features; train/feature_std in the index shows the collapse). The
# group h has no lambda: its orthonormal features make L_geo constant (nets.GroupTransformer).
sweep:
  configs: [sweeps/centering.yaml, sweeps/mlp.yaml]
  grid:
    model.init_args.lambda_geo: [0.0, 0.1, 1.0, 10.0]
    seed_everything: [0, 1, 2]

# python -m wbvs_lightning sweep sweeps/rpr_trunk.yaml --set model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# RPR (supervised p, rpr.yaml) on the main job's extractor, as the paper's MLP h is trained
# (held_trunk.yaml): the same trunk, data and 2,500 steps. From random weights RPR stays at
# "identity" at this budget (rpr.yaml).
sweep:
  configs: [sweeps/centering.yaml, sweeps/rpr.yaml, sweeps/held_trunk.yaml]
  grid:
    seed_everything: [0, 1, 2]

# python -m wbvs_lightning sweep sweeps/batch_pairs.yaml
# Training on every same-object pair of the batch's images (the default; about 650 pairs from
# 64 images of 6 objects) against the batch's 32 given pairs only, for both kinds of h.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    model.init_args.batch_pairs: [true, false]
    model.init_args.transformer: [wbvs_lightning.nets.MLPTransformer, wbvs_lightning.nets.GroupTransformer]
    seed_everything: [0, 1, 2]

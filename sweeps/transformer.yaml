# python -m wbvs_lightning sweep sweeps/transformer.yaml
# The paper's MLP h against the exact group action (the default), everything else the main
# job's: 126-d features (42 points for the group h), the same trunk, images and steps.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    model.init_args.transformer: [wbvs_lightning.nets.MLPTransformer, wbvs_lightning.nets.GroupTransformer]
    seed_everything: [0, 1, 2]

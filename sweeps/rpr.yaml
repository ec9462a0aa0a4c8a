# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/rpr.yaml
# The RPR baseline: the same backbone regressing p directly (supervised), same data.
trainer:
  logger:
    init_args:
      name: rpr
model:
  class_path: wbvs_lightning.models.RPRModule
  init_args:
    regressor:
      class_path: wbvs_lightning.nets.RelativePoseRegressor
# As a sweep over seeds: python -m wbvs_lightning sweep sweeps/rpr.yaml
sweep:
  configs: [sweeps/centering.yaml, sweeps/rpr.yaml]
  grid:
    seed_everything: [0, 1, 2]

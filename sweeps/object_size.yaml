# python -m wbvs_lightning sweep sweeps/object_size.yaml
# The centering zoom s: the object's sqrt(area) as a share of the image side, 0.7 (the default)
# against 0.5.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    data.pair.object_size: [0.5, 0.7]
    seed_everything: [0, 1, 2]

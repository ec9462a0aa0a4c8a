# python -m wbvs_lightning sweep sweeps/masked.yaml
# Segmented input (the default, as the paper feeds it: background and occluders black) against
# raw views with their background and occluders.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    data.pair.mask_background: [true, false]
    seed_everything: [0, 1, 2]

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/transformer.yaml -c sweeps/masked.yaml
# Group transformer on segmented views, as the paper feeds them: everything but the visible
# object (background and occluders) is black.
trainer:
  logger:
    init_args:
      name: group_masked
data:
  pair:
    mask_background: true

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/long.yaml -c sweeps/per_image.yaml
# The extractor standardises each channel of each masked view over the object's own pixels
# (nets/extractor.py, standardize_foreground) in place of ImageNet's fixed statistics, so a
# camera's exposure and white balance are gone before the trunk. Measured with long.yaml,
# seed 0 (results/training/README.md): val median 13.4 deg (long.yaml alone 15.2); one-shot
# 10.4 deg in SAPIEN and 14.2 in Mitsuba (long.yaml alone 11.8 / 17.2).
trainer:
  logger:
    init_args:
      name: per_image
model:
  init_args:
    extractor:
      init_args:
        input_normalization: per_image

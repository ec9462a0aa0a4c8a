# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/long.yaml -c sweeps/per_image.yaml -c sweeps/blur.yaml
# Half the training images softened by a Gaussian of 0.3-0.8 px on the 128-px view
# (data/appearance.py), nothing else drawn. The estimate errs more as an image softens (one-shot
# on ycb6.json in SAPIEN, long.yaml + per_image.yaml: 10.3, 12.8 and 16.8 deg with every frame
# blurred by 0, 0.7 and 1.4 px, results/servo/experiments/image_blur.py), and a path tracer's
# filtered texture or a lens is softer than SAPIEN's raster.
# Measured (seed 0, results/training/README.md): val median 16.2 deg, one-shot 13.1 in SAPIEN and
# 18.2 in Mitsuba, worse in both than long.yaml + per_image.yaml alone (10.4 / 14.2).
trainer:
  logger:
    init_args:
      name: blur
data:
  appearance:
    tone_probability: 0.0
    shadow_probability: 0.0
    blur_probability: 0.5
    blur_sigma_px: 0.8
    noise_probability: 0.0

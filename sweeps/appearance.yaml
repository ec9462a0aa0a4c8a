# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/appearance.yaml
# The main job with each training image's appearance drawn afresh for every pair
# (data/appearance.py, as sweeps/segment_appearance.yaml does for the segmenter): another tone
# curve and exposure (sRGB-like brightening included), soft cast shadows, lens blur and sensor
# noise, each of a pair's two images its own, for cameras unlike SAPIEN's rasteriser. The bank
# is centering.yaml's (the same renders); validation pairs stay as rendered.
# With -c sweeps/long.yaml -c sweeps/per_image.yaml (seed 0, results/training/README.md): val
# median 16.2 deg; one-shot 13.2 deg in SAPIEN and 14.4 in Mitsuba, 1.10x (seed 1: 13.0 / 13.7,
# 1.06x; per_image.yaml without it 10.4 / 14.2, 1.36x): the camera-robust model of issue 40.
trainer:
  logger:
    init_args:
      name: main_appearance
data:
  appearance:
    tone_probability: 0.7
    shadow_probability: 0.4
    blur_probability: 0.4
    noise_probability: 0.4

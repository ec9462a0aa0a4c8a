# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/appearance.yaml
# The main job with each training image's appearance drawn afresh for every pair
# (data/appearance.py, as sweeps/segment_appearance.yaml does for the segmenter): another tone
# curve and exposure (sRGB-like brightening included), soft cast shadows, lens blur and sensor
# noise, each of a pair's two images its own, for cameras unlike SAPIEN's rasteriser. The bank
# is centering.yaml's (the same renders); validation pairs stay as rendered.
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

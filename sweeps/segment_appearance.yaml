# python -m wbvs_lightning fit -c sweeps/segment.yaml -c sweeps/segment_appearance.yaml
# The segmenter with its training images' appearance drawn afresh at each read
# (data/appearance.py): another tone curve and exposure (sRGB-like brightening included), soft
# cast shadows, lens blur and sensor noise, for cameras unlike SAPIEN's rasteriser. The banks
# are segment.yaml's (the same renders); validation images stay as rendered.
trainer:
  logger:
    init_args:
      name: segment_appearance
data:
  appearance:
    tone_probability: 0.7
    shadow_probability: 0.4
    blur_probability: 0.4
    noise_probability: 0.4

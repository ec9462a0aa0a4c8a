# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/exposure.yaml
# The main job with each training image's exposure, tone curve and white balance drawn afresh
# for every pair (data/appearance.py), nothing else changed: no shadows, blur or noise. The
# main job's estimate errs more as an image brightens (14.0, 14.9 and 18.8 deg one-shot on
# ycb6.json in SAPIEN at gains 0.87, 1 and 1.15), and a camera's exposure is its own. The bank
# is centering.yaml's (the same renders); validation pairs stay as rendered.
trainer:
  logger:
    init_args:
      name: main_exposure
data:
  appearance:
    tone_probability: 0.8
    gamma_range: [0.8, 1.25]
    gain_range: [0.7, 1.4]
    white_balance_range: [0.9, 1.1]
    shadow_probability: 0.0
    blur_probability: 0.0
    noise_probability: 0.0

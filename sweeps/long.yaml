# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/long.yaml
# The main job for longer, the way this project measured to learn the master chef can too on
# a 2-core CPU (about 44 min with the bank build instead of 30): 4,500 steps, the rate held
# after the warm-up for 60 % of the rest and brought to 0 by a cosine over the last 40 %, as the
# can leaves its plateau only late and while the rate is high.
trainer:
  max_steps: 4500
  logger:
    init_args:
      name: long
model:
  init_args:
    cosine_fraction: 0.4

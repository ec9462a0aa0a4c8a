# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/long.yaml
# The main job for longer (about 44 min with the bank build on a 2-core CPU instead of 30):
# 4,500 steps, the rate held after the warm-up for 60 % of the rest and brought to 0 by a
# cosine over the last 40 %. Measured: val median 12.8 +- 0.9 deg over 3 seeds (the main job
# 16.3 +- 1.1); the master chef can, which leaves its plateau only late and while the rate is
# high, learnt in one seed of three.
trainer:
  max_steps: 4500
  logger:
    init_args:
      name: long
model:
  init_args:
    cosine_fraction: 0.4

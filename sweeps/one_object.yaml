# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/one_object.yaml
# The prototype's setting (one object, where it reached 7.7 deg) under this data's full
# randomisation (radius, jitter, roll, light, background, occluders): group h, one asymmetric
# object, 1,200 views, 1,500 steps (about 25 min on 2 cores).
trainer:
  max_steps: 1500
  val_check_interval: 250
  logger:
    init_args:
      name: one_object
data:
  objects: [035_power_drill]
  views_per_object: 1200

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/top_views.yaml
# The main job on views drawn uniform in elevation instead of area-uniform on the hemisphere:
# a quarter of them from above 70 deg (against 7 %), where CNS's tabletop protocol puts every
# camera and where the main job is weaker for four of the six objects. Measured in seed 0: the
# top views gain, the mustard bottle's does not, the can is not learnt (results/training/README.md).
# As a 1,000-step fine-tune of the camera-robust model (long + per_image + appearance, seed 0):
# the SAPIEN CNS file 0.854 -> 0.917, the can kept (results/servo/README.md).
trainer:
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: top_views
data:
  render:
    elevation_sampling: uniform

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/abs_pose.yaml
# The paper's PoseCNN row, trained here: the same trunk regressing each view's camera pose in
# the object frame from the renders' ground truth (3-D supervision the method does without);
# p of a pair is composed from the two estimates. Servo it with --controller abs.
trainer:
  logger:
    init_args:
      name: abs_pose
model:
  class_path: wbvs_lightning.models.AbsolutePoseModule
  init_args:
    regressor:
      class_path: wbvs_lightning.nets.AbsolutePoseRegressor
# As a sweep over seeds: python -m wbvs_lightning sweep sweeps/abs_pose.yaml
sweep:
  configs: [sweeps/centering.yaml, sweeps/abs_pose.yaml]
  grid:
    seed_everything: [0, 1, 2]

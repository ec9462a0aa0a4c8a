# python -m wbvs_lightning sweep sweeps/abs_pose_trunk.yaml --set model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# The absolute-pose baseline (abs_pose.yaml, the paper's PoseCNN row) on the main job's
# extractor, as the paper's MLP h is trained (held_trunk.yaml): the same trunk, data and
# 2,500 steps.
sweep:
  configs: [sweeps/centering.yaml, sweeps/abs_pose.yaml, sweeps/held_trunk.yaml]
  grid:
    seed_everything: [0, 1, 2]

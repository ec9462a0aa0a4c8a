# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/rpr.yaml -c sweeps/held_trunk.yaml --model.init_args.extractor.init_args.weights=<the main job's best.ckpt>
# A head trained on a fit's extractor at the paper's network's budget (sweeps/mlp.yaml): the
# extractor held for 2,000 steps while the head learns, then everything trains for 500. Table
# I's supervised baselines (rpr_trunk.yaml, abs_pose_trunk.yaml) use it so that they share
# ours' trunk, data and budget and differ from the MLP h in their head and supervision alone.
trainer:
  max_steps: 2500
model:
  init_args:
    hold_pretrained_steps: 2000

# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/no_centering.yaml
# The paper's Table II ablation: raw (uncentred) views, so p is the full relative pose
# (translation + rotation) instead of the rotation between the two centred virtual cameras.
trainer:
  logger:
    init_args:
      name: no_centering
data:
  pair:
    centering: false
# As a sweep (python -m wbvs_lightning sweep sweeps/no_centering.yaml): the group h with and
# without centering; its free centroid lets the group action translate (uncentred p).
sweep:
  configs: [sweeps/centering.yaml, sweeps/transformer.yaml]
  grid:
    data.pair.centering: [true, false]
    model.init_args.transformer.init_args.free_centroid: [true]
    seed_everything: [0, 1, 2]

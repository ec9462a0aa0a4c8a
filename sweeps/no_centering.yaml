# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/no_centering.yaml
# The paper's Table II ablation: raw (uncentred) views, so p is the full relative pose
# (translation + rotation) instead of the rotation between the two centred virtual cameras;
# the group h's free centroid lets its action translate.
trainer:
  logger:
    init_args:
      name: no_centering
model:
  init_args:
    transformer:
      init_args:
        free_centroid: true
data:
  pair:
    centering: false
# As a sweep (python -m wbvs_lightning sweep sweeps/no_centering.yaml): with and without
# centering.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    data.pair.centering: [true, false]
    model.init_args.transformer.init_args.free_centroid: [true]
    seed_everything: [0, 1, 2]

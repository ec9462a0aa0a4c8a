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
# As a sweep (python -m wbvs_lightning sweep sweeps/no_centering.yaml): the uncentred arm of
# Table II, 3 seeds at the main job's budget. The centred arm is the main job itself
# (sweeps/transformer.yaml's GroupTransformer points), whose centred pairs have no translation
# for a free centroid to learn.
sweep:
  configs: [sweeps/centering.yaml]
  grid:
    data.pair.centering: [false]
    model.init_args.transformer.init_args.free_centroid: [true]
    seed_everything: [0, 1, 2]

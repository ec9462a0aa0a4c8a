# python -m wbvs_lightning fit -c sweeps/centering.yaml
# The main job: the paper's method (a Siamese f and an equivariant h trained by L_equi) on
# segmented, object-centred 128 px views filling 0.7 of the frame, with h an exact group
# action (K x 3 orthonormal point features, closed-form Procrustes inference) and a
# MobileNetV3-small trunk, trained on every same-object pair of each batch, half of the pairs
# starting at one of each object's 32 anchor views (so the master chef can's turn about its
# axis is learnt); sized for a 2-core CPU (about 30 min with the bank build). The paper's ResNet18 + MLP h: add -c sweeps/mlp.yaml;
# GPU scale: add -c sweeps/gpu.yaml.
seed_everything: 0
trainer:
  max_steps: 3000
  val_check_interval: 250
  check_val_every_n_epoch: null
  log_every_n_steps: 25
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: centering
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/rot_err_median
        mode: min
        filename: best
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # the latest weights, at every validation
      init_args:
        filename: last
        enable_version_counter: false
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: wbvs_lightning.callbacks.ServoEvalCallback
      init_args:
        episodes: ycb6.json
        every_n_epochs: 2
        max_episodes: 6
        max_steps: 5
model:
  class_path: wbvs_lightning.models.EquivariantModule
  init_args:
    extractor:
      class_path: wbvs_lightning.nets.FeatureExtractor
      init_args:
        feature_dim: 126
        backbone: mobilenet_v3_small
        channels_last: true
        weights: null
    transformer:
      class_path: wbvs_lightning.nets.GroupTransformer
    lambda_geo: 1.0
    batch_pairs: true
    geo_scale: 1.0
    optimizer:
      class_path: torch.optim.AdamW
      init_args:
        lr: 0.001
        weight_decay: 0.0001
    warmup_steps: 100
data:
  mode: bank
  objects: [002_master_chef_can, 003_cracker_box, 005_tomato_soup_can, 006_mustard_bottle, 009_gelatin_box, 035_power_drill]
  render:
    image_size: 128
  pair:
    centering: true
    object_size: 0.7
    mask_background: true
  views_per_object: 2000
  eval_views_per_object: 60
  train_pairs: 4000
  val_pairs: 384
  test_pairs: 384
  batch_size: 32
  num_workers: 0
  cache_dir: runs/cache
  precompute_views: true
  anchor_share: 0.5

# lightning.pytorch==2.6.6
seed_everything: 0
trainer:
  accelerator: auto
  strategy: auto
  devices: auto
  num_nodes: 1
  precision: null
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: long_perimage_appearance_seed0
      version: null
      prefix: ''
      flush_logs_every_n_steps: 100
  callbacks:
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      dirpath: null
      filename: best
      monitor: val/rot_err_median
      verbose: false
      save_last: null
      save_top_k: 1
      save_on_exception: false
      save_weights_only: false
      mode: min
      auto_insert_metric_name: false
      every_n_train_steps: null
      train_time_interval: null
      every_n_epochs: null
      save_on_train_epoch_end: null
      enable_version_counter: true
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      dirpath: null
      filename: last
      monitor: null
      verbose: false
      save_last: null
      save_top_k: 1
      save_on_exception: false
      save_weights_only: false
      mode: min
      auto_insert_metric_name: true
      every_n_train_steps: null
      train_time_interval: null
      every_n_epochs: null
      save_on_train_epoch_end: null
      enable_version_counter: false
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: null
      log_momentum: false
      log_weight_decay: false
  - class_path: wbvs_lightning.callbacks.ServoEvalCallback
    init_args:
      episodes: ycb6.json
      every_n_epochs: 2
      max_episodes: 6
      max_steps: 5
      eps: 0.03
      masks: simulator
      segmenter: null
  fast_dev_run: false
  max_epochs: null
  min_epochs: null
  max_steps: 4500
  min_steps: null
  max_time: null
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  limit_predict_batches: null
  overfit_batches: 0.0
  val_check_interval: 250
  check_val_every_n_epoch: null
  num_sanity_val_steps: null
  log_every_n_steps: 25
  enable_checkpointing: null
  enable_progress_bar: null
  enable_model_summary: null
  accumulate_grad_batches: 1
  gradient_clip_val: null
  gradient_clip_algorithm: null
  deterministic: null
  benchmark: null
  inference_mode: false
  use_distributed_sampler: false
  profiler: null
  detect_anomaly: false
  barebones: false
  plugins: null
  sync_batchnorm: false
  reload_dataloaders_every_n_epochs: 0
  default_root_dir: null
  enable_autolog_hparams: true
  model_registry: null
model:
  class_path: wbvs_lightning.models.EquivariantModule
  init_args:
    extractor:
      class_path: wbvs_lightning.nets.FeatureExtractor
      init_args:
        feature_dim: 126
        backbone: mobilenet_v3_small
        weights: null
        hidden_dim: 512
        channels_last: true
        compile: false
        bn_momentum: null
        input_normalization: per_image
    transformer:
      class_path: wbvs_lightning.nets.GroupTransformer
      init_args:
        orthonormalize: true
        free_centroid: false
        orthonormalization: qr
    lambda_geo: 1.0
    geo_scale: 1.0
    translation_weight: 1.0
    inference:
      starts: 8
      steps: 100
      lr: 0.05
      closed_form: true
    batch_pairs: true
    aux_rotation_weight: 0.0
    optimizer:
      class_path: torch.optim.AdamW
      init_args:
        lr: 0.001
        betas:
        - 0.9
        - 0.999
        eps: 1.0e-08
        weight_decay: 0.0001
        amsgrad: false
        maximize: false
        foreach: null
        capturable: false
        differentiable: false
        fused: null
    lr_schedule: cosine
    warmup_steps: 100
    cosine_fraction: 0.4
    max_loss: 10000.0
    hold_pretrained_steps: 0
data:
  objects:
  - 002_master_chef_can
  - 003_cracker_box
  - 005_tomato_soup_can
  - 006_mustard_bottle
  - 009_gelatin_box
  - 035_power_drill
  asset_root: null
  mode: bank
  render:
    image_size: 128
    supersample: 2
    fov_deg: 45.0
    radius_range:
    - 0.4
    - 0.6
    lookat_jitter: 0.04
    min_elevation_deg: 10.0
    max_occluders: 2
    occluder_probability: 0.5
    randomize_lighting: true
    lights: 0
    background: random
    elevation_sampling: area
    min_mask_fraction: 0.01
    allow_truncation: false
  pair:
    centering: true
    object_size: 0.7
    mask_background: true
    min_angle_deg: 0.0
    max_angle_deg: 180.0
  train_pairs: 4000
  val_pairs: 384
  test_pairs: 384
  views_per_object: 2000
  eval_views_per_object: 60
  batch_size: 32
  num_workers: 0
  bank_workers: 2
  seed: 0
  cache_dir: runs/cache
  precompute_views: true
  anchor_share: 0.5
  anchor_views: 32
  appearance:
    tone_probability: 0.7
    gamma_range:
    - 0.4
    - 1.1
    gain_range:
    - 0.75
    - 1.3
    white_balance_range:
    - 1.0
    - 1.0
    shadow_probability: 0.4
    shadow_range:
    - 0.35
    - 0.85
    shadow_softness: 0.08
    blur_probability: 0.4
    blur_sigma_px: 1.2
    noise_probability: 0.4
    noise_sigma: 0.03
sweep: null
optimizer: null
lr_scheduler: null
ckpt_path: null
weights_only: null

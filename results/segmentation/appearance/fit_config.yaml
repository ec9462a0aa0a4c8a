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
      name: segment_appearance
      version: null
      prefix: ''
      flush_logs_every_n_steps: 100
  callbacks:
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      dirpath: null
      filename: best
      monitor: val/miou
      verbose: false
      save_last: null
      save_top_k: 1
      save_on_exception: false
      save_weights_only: false
      mode: max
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
  fast_dev_run: false
  max_epochs: null
  min_epochs: null
  max_steps: 3500
  min_steps: null
  max_time: null
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  limit_predict_batches: null
  overfit_batches: 0.0
  val_check_interval: 500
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
  inference_mode: true
  use_distributed_sampler: true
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
  class_path: wbvs_lightning.models.SegmentationModule
  init_args:
    net:
      class_path: wbvs_lightning.nets.Segmenter
      init_args:
        arch: unet
        channels:
        - 16
        - 32
        - 64
        - 128
        stem_stride: 2
        weights_backbone: null
        channels_last: true
        refine_channels: 0
    dice_weight: 1.0
    dice_per_image: true
    optimizer:
      class_path: torch.optim.AdamW
      init_args:
        lr: 0.003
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
    max_loss: 1000.0
data:
  objects:
  - 002_master_chef_can
  - 003_cracker_box
  - 005_tomato_soup_can
  - 006_mustard_bottle
  - 009_gelatin_box
  - 035_power_drill
  distractors: null
  asset_root: null
  clutter:
    image_size: 384
    fov_deg: 45.0
    radius_range:
    - 0.2
    - 0.9
    min_elevation_deg: 20.0
    lookat_jitter: 0.1
    distractors:
    - 0
    - 5
    table_probability: 0.7
    light_probability: 0.8
    occluder_probability: 0.4
    noise_probability: 0.5
    min_visible_px: 64
  appearance:
    tone_probability: 0.7
    gamma_range:
    - 0.4
    - 1.1
    gain_range:
    - 0.75
    - 1.3
    shadow_probability: 0.4
    shadow_range:
    - 0.35
    - 0.85
    shadow_softness: 0.08
    blur_probability: 0.4
    blur_sigma_px: 1.2
    noise_probability: 0.4
    noise_sigma: 0.03
  image_size: 192
  train_images: 4200
  val_images: 300
  batch_size: 16
  num_workers: 0
  bank_workers: 2
  seed: 0
  cache_dir: runs/cache
sweep: null
optimizer: null
lr_scheduler: null
ckpt_path: null
weights_only: null

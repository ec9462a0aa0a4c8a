# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/gpu.yaml
# The paper's scale on a GPU: 224 px, 20,000 views per object, 140,000 pairs per epoch.
# The bank (6 objects x 20,000 views at 224 px) takes about 30 GB in data.cache_dir.
trainer:
  accelerator: gpu
  devices: 1
  precision: 16-mixed
  max_steps: -1
  max_epochs: 30
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
  log_every_n_steps: 50
model:
  init_args:
    extractor:
      init_args:
        weights: null  # 'imagenet' as in the paper, where the weights can be downloaded
    warmup_steps: 1000
data:
  render:
    image_size: 224
    supersample: 1
  views_per_object: 20000
  eval_views_per_object: 500
  train_pairs: 140000
  val_pairs: 2048
  test_pairs: 2048
  batch_size: 64
  num_workers: 8
  bank_workers: 8  # 120,000 views: one process each renders 1/8 of them
  precompute_views: false  # 20,000 views x 7 objects at 224 px would not fit in memory

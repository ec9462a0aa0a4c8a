# python -m wbvs_lightning fit -c sweeps/segment.yaml
# The segmenter the servo loop and the Python API use instead of the simulator's mask: a light
# U-Net (background + the six objects, 192 px input) trained by cross-entropy + Dice (image by
# image) on cluttered, perturbed tabletop renders (distractors among the ten YCB meshes, changed
# light, occluders, RGB noise, random backgrounds) labelled by SAPIEN's per-actor segmentation:
# no human labels. Sized for a 2-core CPU (about 20 min with the banks).
seed_everything: 0
trainer:
  max_steps: 3500
  val_check_interval: 500
  check_val_every_n_epoch: null
  log_every_n_steps: 25
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: segment
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/miou
        mode: max
        filename: best
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: last
        enable_version_counter: false
model:
  class_path: wbvs_lightning.models.SegmentationModule
  init_args:
    net:
      class_path: wbvs_lightning.nets.Segmenter
      init_args:
        arch: unet
        channels: [16, 32, 64, 128]
        stem_stride: 2
        channels_last: true
    dice_weight: 1.0
    dice_per_image: true
    optimizer:
      class_path: torch.optim.AdamW
      init_args:
        lr: 0.003
        weight_decay: 0.0001
    warmup_steps: 100
data:
  objects: [002_master_chef_can, 003_cracker_box, 005_tomato_soup_can, 006_mustard_bottle, 009_gelatin_box, 035_power_drill]
  image_size: 192
  train_images: 4200
  val_images: 300
  batch_size: 16
  bank_workers: 2
  cache_dir: runs/cache

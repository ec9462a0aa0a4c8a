# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/wandb.yaml
# Log to Weights & Biases instead of CSV, offline (sync later with `wandb sync runs/wandb/...`)
# unless WANDB_MODE=online is set.
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      save_dir: runs
      project: wbvs_lightning
      offline: true

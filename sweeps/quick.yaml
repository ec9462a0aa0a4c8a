# python -m wbvs_lightning sweep sweeps/lambda.yaml --add_config sweeps/quick.yaml --set seed_everything=0
# The CPU ablation scale appended to every point of a sweep: 150 steps, one validation at the
# end on 192 pairs, no servo evaluation during training (run the servo benchmark afterwards).
trainer:
  max_steps: 150
  val_check_interval: 150
  callbacks:  # centering.yaml's list without the servo evaluation
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/rot_err_median
        mode: min
        filename: best
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: last
        enable_version_counter: false
model:
  init_args:
    warmup_steps: 20
data:
  val_pairs: 192

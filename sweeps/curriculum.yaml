# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/curriculum.yaml
# Group transformer with a baseline curriculum: pairs up to 45 deg apart at first, widening
# to 180 deg by mid-training (the validation pairs stay wide throughout).
trainer:
  logger:
    init_args:
      name: group_curriculum
  callbacks+:
    - class_path: wbvs_lightning.callbacks.BaselineCurriculum
      init_args:
        start_deg: 45
        end_deg: 180
        ramp_fraction: 0.5

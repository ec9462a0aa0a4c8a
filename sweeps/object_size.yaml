# python -m wbvs_lightning fit -c sweeps/centering.yaml -c sweeps/transformer.yaml -c sweeps/object_size.yaml
# Group transformer on centred views that fill the frame: the centering zoom s makes the
# object's sqrt(area) 0.7 of the image side instead of 0.5.
trainer:
  logger:
    init_args:
      name: group_object_size_0.7
data:
  pair:
    object_size: 0.7

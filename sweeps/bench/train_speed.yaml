# python -m wbvs_lightning bench-train --variants sweeps/bench/train_speed.yaml --steps 10 -- -c sweeps/centering.yaml --data.views_per_object=64 --data.eval_views_per_object=8 --data.cache_dir=runs/cache_bench
# Training speed side by side, each variant in its own process on the main job's settings:
# the previous default (ResNet18 at 64 px, eager, 2 threads) first, then what was tried against
# it; the last row is the main job itself (MobileNetV3-small, channels_last, 128 px).
resnet18 64px (previous default):
  overrides:
    - --model.init_args.extractor.init_args.backbone=resnet18
    - --model.init_args.extractor.init_args.channels_last=false
    - --data.render.image_size=64
resnet18 64px channels_last:
  overrides:
    - --model.init_args.extractor.init_args.backbone=resnet18
    - --data.render.image_size=64
resnet18 64px compiled:
  overrides:
    - --model.init_args.extractor.init_args.backbone=resnet18
    - --model.init_args.extractor.init_args.channels_last=false
    - --data.render.image_size=64
    - --model.init_args.extractor.init_args.compile=true
resnet18 64px 1 thread:
  overrides:
    - --model.init_args.extractor.init_args.backbone=resnet18
    - --model.init_args.extractor.init_args.channels_last=false
    - --data.render.image_size=64
  threads: 1
resnet18 64px 2 threads, 1 inter-op:
  overrides:
    - --model.init_args.extractor.init_args.backbone=resnet18
    - --model.init_args.extractor.init_args.channels_last=false
    - --data.render.image_size=64
  interop_threads: 1
mobilenet_v3_small 64px:
  overrides:
    - --model.init_args.extractor.init_args.channels_last=false
    - --data.render.image_size=64
mobilenet_v3_small 64px channels_last:
  overrides:
    - --data.render.image_size=64
mobilenet_v3_small 64px channels_last compiled:
  overrides:
    - --data.render.image_size=64
    - --model.init_args.extractor.init_args.compile=true
shufflenet_v2 128px channels_last:
  overrides:
    - --model.init_args.extractor.init_args.backbone=shufflenet_v2_x1_0
mobilenet_v3_small 96px channels_last:
  overrides:
    - --data.render.image_size=96
mobilenet_v3_small 128px channels_last (main job): {}

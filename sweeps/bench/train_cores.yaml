# python -m wbvs_lightning bench-train --variants sweeps/bench/train_cores.yaml --steps 20 -- -c sweeps/centering.yaml --data.views_per_object=64 --data.eval_views_per_object=8 --data.cache_dir=runs/cache_bench
# Ways to put the second core to work in one fit of the main job (MobileNetV3-small,
# channels_last, 128 px, 2 threads), each in its own process: pair preparation in a DataLoader
# worker beside the training process, the trunk compiled by inductor, one inter-op thread; and
# one thread, the half of a two-process (data-parallel) split.
main job:
  overrides: []
pairs made in 1 DataLoader worker:
  overrides: [--data.num_workers=1]
trunk compiled (inductor):
  overrides: [--model.init_args.extractor.init_args.compile=true]
2 threads, 1 inter-op:
  interop_threads: 1
1 thread:
  threads: 1

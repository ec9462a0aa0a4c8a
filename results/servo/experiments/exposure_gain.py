"""The learned stage's one-shot estimate with every image's exposure changed by a fixed
per-channel gain before the model (issue 40; a diagnostic, nothing kept): how much of the
Mitsuba gap is exposure and white balance, and how the model takes a brighter SAPIEN image.

    .venv/bin/python results/servo/experiments/exposure_gain.py CKPT --gain 0.87,0.87,0.87 \
        --world mitsuba --out results/servo/worlds/estimate_seed0d_mitsuba_gain_0.87.csv

The same pairs as ``bench-estimate --episodes '[ycb6.json]' --rolls '[1]'``; every image the
estimator reads (target and current) is multiplied by the gain, clipped at 255. A gain fitted
on Mitsuba's images is a diagnostic only: no part of the project is fitted to that world.
"""

import argparse
from collections.abc import Callable

import numpy as np

import wbvs_lightning.estimator as estimator
from wbvs_lightning.experiments import bench_estimate


def estimate_with_images_changed(
    change: Callable[[np.ndarray], np.ndarray], ckpt: str, world: str, out: str
) -> None:
    """``ycb6.json``'s one-shot errors (rolls 1) with every ``(B, H, W, 3)`` uint8 batch the
    estimator reads passed through ``change`` first; written to ``out`` and summarised."""
    as_read = estimator.batched_images
    estimator.batched_images = lambda images: change(as_read(images))
    errors = bench_estimate.first_step_errors(ckpt, ["ycb6.json"], [1], world=world)
    errors.to_csv(out, index=False)
    print(bench_estimate.summary(errors).to_string())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt")
    parser.add_argument("--gain", required=True, help="r,g,b (or one value for all three)")
    parser.add_argument("--world", default="mitsuba")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    gain = np.broadcast_to(np.array([float(g) for g in args.gain.split(",")]), (3,))
    estimate_with_images_changed(
        lambda images: np.clip(np.round(images * gain), 0, 255).astype(np.uint8),
        args.ckpt,
        args.world,
        args.out,
    )


if __name__ == "__main__":
    main()

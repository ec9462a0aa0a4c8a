"""The learned stage's one-shot estimate with every image's sRGB encoding undone before the
model (issue 40; measured, not kept): does a camera's tone curve, inverted, bring Mitsuba's
sRGB images nearer SAPIEN's unencoded shading the model was trained on?

    .venv/bin/python results/servo/experiments/srgb_decode.py CKPT --world mitsuba \
        --out results/servo/worlds/estimate_seed0d_mitsuba_srgb_decoded.csv

The same pairs as ``bench-estimate --episodes '[ycb6.json,/work/fresh/ycb6_seed727.json]'
--rolls '[1]'``; every image the estimator reads (target and current) goes through the sRGB
decoding curve (IEC 61966-2-1) first.
"""

import argparse

import numpy as np

import wbvs_lightning.estimator as estimator
from wbvs_lightning.experiments import bench_estimate

LEVELS = np.arange(256) / 255
SRGB_TO_LINEAR = np.round(
    255 * np.where(LEVELS <= 0.04045, LEVELS / 12.92, ((LEVELS + 0.055) / 1.055) ** 2.4)
).astype(np.uint8)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt")
    parser.add_argument("--world", default="mitsuba")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    encoded = estimator.batched_images
    estimator.batched_images = lambda images: SRGB_TO_LINEAR[encoded(images)]
    files = ["ycb6.json", "/work/fresh/ycb6_seed727.json"]
    errors = bench_estimate.first_step_errors(args.ckpt, files, [1], world=args.world)
    errors.to_csv(args.out, index=False)
    print(bench_estimate.summary(errors).to_string())


if __name__ == "__main__":
    main()

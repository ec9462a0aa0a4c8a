"""The learned stage's one-shot estimate with every image blurred by a Gaussian before the
model (issue 40; a diagnostic, nothing kept): how much a softer image, as a path tracer's
filtered texture or a camera's lens gives, moves the estimate.

    .venv/bin/python results/servo/experiments/image_blur.py CKPT --sigma 1.0 \
        --world sapien --out results/servo/worlds/estimate_longperimage_seed0_sapien_blur_1.0.csv

The same pairs as ``bench-estimate --episodes '[ycb6.json]' --rolls '[1]'``; every image the
estimator reads (target and current) is blurred with ``sigma`` px on the 384-px frame.
"""

import argparse

import cv2
import numpy as np
from exposure_gain import estimate_with_images_changed


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt")
    parser.add_argument("--sigma", type=float, required=True, help="Gaussian blur, px")
    parser.add_argument("--world", default="sapien")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    estimate_with_images_changed(
        lambda images: np.stack([cv2.GaussianBlur(image, (0, 0), args.sigma) for image in images]),
        args.ckpt,
        args.world,
        args.out,
    )


if __name__ == "__main__":
    main()

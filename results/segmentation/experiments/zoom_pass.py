"""An experiment, not part of the package: a second, zoomed pass of the segmenter. After the
``MaskPredictor``'s mask, the image is cut around the mask's box (its side and a half on each
side: twice the box), at twice the first pass's resolution (at most the net's input side), and
segmented again; that pass's mask replaces the first. Prints the IoU per object of both on
``bench-segment``'s fresh renders.

    S=runs/segment_v4/version_0/checkpoints/best.ckpt
    python results/segmentation/experiments/zoom_pass.py $S --images 120

Measured in ``results/segmentation/README.md``, section "The tomato soup can"; not kept.
"""

import argparse

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from wbvs_lightning.data.segmentation import images_to_tensor
from wbvs_lightning.experiments import bench_segment
from wbvs_lightning.masks import MaskPredictor
from wbvs_lightning.sim.clutter import ClutterConfig

MARGIN = 0.5  # of the box's side, on each side
MULTIPLE = 16  # the U-Net's input sides divide by this


class ZoomedMasks(MaskPredictor):
    def mask(self, image: np.ndarray, object_id: str) -> np.ndarray:
        image = np.asarray(image)
        first = self.masks(image[None], object_id)[0]
        if not first.any():
            return first
        height, width = first.shape
        rows, columns = np.nonzero(first)
        box = max(rows.max() - rows.min() + 1, columns.max() - columns.min() + 1)
        scale = 2 * self.module.image_size / max(height, width)
        size = MULTIPLE * round(box * (1 + 2 * MARGIN) * scale / MULTIPLE)
        size = int(np.clip(size, 32, self.module.image_size))
        side = int(round(size / scale))
        if side >= 0.75 * max(height, width):
            return first
        top = int(np.clip((rows.min() + rows.max()) // 2 - side // 2, 0, height - side))
        left = int(np.clip((columns.min() + columns.max()) // 2 - side // 2, 0, width - side))
        crop = image[top : top + side, left : left + side]
        shrink = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
        small = cv2.resize(crop, (size, size), interpolation=shrink)
        label = self.module.objects.index(object_id) + 1
        with torch.no_grad():
            logits = self.module(images_to_tensor(small[None]).to(self.device))
            others = torch.cat([logits[:, :label], logits[:, label + 1 :]], 1)
            margin = logits[:, label : label + 1] - others.amax(1, keepdim=True)
            margin = F.interpolate(margin, size=(side, side), mode="bilinear")[0, 0]
        zoomed = np.zeros_like(first)
        zoomed[top : top + side, left : left + side] = margin.cpu().numpy() > 0
        return self._clean(zoomed)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("segmenter")
    parser.add_argument("--images", type=int, default=120)
    parser.add_argument("--image-size", type=int, default=384)
    args = parser.parse_args()
    for predictor in (MaskPredictor, ZoomedMasks):
        figures = bench_segment.measure(
            predictor.load(args.segmenter), args.images, 1000, ClutterConfig(args.image_size)
        )
        ious = ", ".join(f"{name} {iou:.3f}" for name, iou in figures["iou"].items())
        print(f"{predictor.__name__}: mean {figures['miou']:.3f}; {ious}", flush=True)


if __name__ == "__main__":
    main()

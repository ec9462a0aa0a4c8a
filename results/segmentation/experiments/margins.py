"""An experiment, not part of the package: the segmenter's masks at ``bench-segment``'s size
(fresh renders at the wrist camera's 384 px) with the object's margin over the other classes
thresholded at ``tau`` instead of 0 (a bias against, or for, the object), IoU per object; and
where the tomato soup can's wrong pixels lie at ``tau = 0``: taken for it (false) or missed.

    S=runs/segment_v4/version_0/checkpoints/best.ckpt
    python results/segmentation/experiments/margins.py $S --images 240

Measured in ``results/segmentation/README.md``, section "The tomato soup can"; not kept.
"""

import argparse

import numpy as np
import torch
from torch.nn import functional as F

from wbvs_lightning.data.segmentation import image_rng, images_to_tensor, other_objects, reduce_rgb
from wbvs_lightning.masks import MaskPredictor
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.clutter import ClutterConfig, ClutterRenderer

TAUS = (-0.5, 0.0, 0.5, 1.0, 2.0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("segmenter")
    parser.add_argument("--images", type=int, default=240)
    args = parser.parse_args()
    predictor = MaskPredictor.load(args.segmenter)
    objects = load_objects(predictor.objects)
    renderer = ClutterRenderer(objects, other_objects(predictor.objects), ClutterConfig())
    counts = np.zeros((len(TAUS), len(objects), 2))  # intersection, union
    can = predictor.objects.index("005_tomato_soup_can")
    wrong = np.zeros(2)  # the can's pixels: taken for it, missed
    for index in range(args.images):
        which = index % len(objects)
        image = renderer.render(which, image_rng(1000, index))
        truth = image.labels == which + 1
        inputs = images_to_tensor(reduce_rgb(image.rgb[None], predictor.module.image_size))
        with torch.no_grad():
            logits = predictor.module(inputs)
            others = torch.cat([logits[:, : which + 1], logits[:, which + 2 :]], 1)
            margin = logits[:, which + 1 : which + 2] - others.amax(1, keepdim=True)
            margin = F.interpolate(margin, size=truth.shape, mode="bilinear")[0, 0].numpy()
        for row, tau in enumerate(TAUS):
            mask = predictor._clean(margin > tau)
            counts[row, which] += [(mask & truth).sum(), (mask | truth).sum()]
            if tau == 0 and which == can:
                wrong += [(mask & ~truth).sum(), (~mask & truth).sum()]
    for tau, (intersection, union) in zip(TAUS, counts.transpose(0, 2, 1), strict=True):
        iou = intersection / np.maximum(union, 1)
        each = ", ".join(f"{o} {v:.3f}" for o, v in zip(predictor.objects, iou, strict=True))
        print(f"tau {tau:+.1f}: mean {iou.mean():.3f}; {each}")
    print(f"the can at tau 0: {wrong[0]:.0f} px taken for it, {wrong[1]:.0f} px missed")


if __name__ == "__main__":
    main()

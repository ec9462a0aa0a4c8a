"""The segmenter as the servo loop uses it (a benchmark, not a test): the IoU of the masks it
gives for one object per image, and the time per mask, on fresh cluttered renders at the servo
camera's resolution."""

import time

import numpy as np
import pandas as pd

from ..data.segmentation import image_rng, other_objects
from ..masks import MaskPredictor
from ..sim.assets import load_objects
from ..sim.clutter import ClutterConfig, ClutterRenderer


def measure(
    predictor: MaskPredictor,
    images: int,
    seed: int,
    clutter: ClutterConfig,
    asset_root: str | None = None,
) -> dict:
    """Image ``i`` shows object ``i mod objects`` among every other object of the asset root
    (as the banks draw them, from ``seed``); its mask is the ``MaskPredictor``'s (cleaned, at
    the image's resolution). Returns IoU per object (summed over its images' pixels), their
    mean, the share of images where the object was found nowhere, and ms per mask."""
    objects = load_objects(predictor.objects, asset_root)
    pool = other_objects(predictor.objects, asset_root)
    renderer = ClutterRenderer(objects, pool, clutter)
    counts = np.zeros((len(objects), 2))  # intersection, union
    missed = np.zeros(len(objects))
    seconds = []
    warm_up = renderer.render(0, image_rng(seed + 1, 0))  # builds the scene and the net once
    predictor.mask(warm_up.rgb, objects[0].object_id)
    for index in range(images):
        which = index % len(objects)
        image = renderer.render(which, image_rng(seed, index))
        started = time.perf_counter()
        mask = predictor.mask(image.rgb, objects[which].object_id)
        seconds.append(time.perf_counter() - started)
        truth = image.labels == which + 1
        counts[which] += [(mask & truth).sum(), (mask | truth).sum()]
        missed[which] += not mask.any()
    shown = np.bincount(np.arange(images) % len(objects), minlength=len(objects))
    iou = counts[:, 0] / np.maximum(counts[:, 1], 1)
    return {
        "iou": {asset.object_id: float(v) for asset, v in zip(objects, iou, strict=True)},
        "miou": float(iou.mean()),
        "missed": {
            asset.object_id: float(m / max(n, 1))
            for asset, m, n in zip(objects, missed, shown, strict=True)
        },
        "ms_per_mask": 1000 * float(np.median(seconds)),
        "ms_per_mask_mean": 1000 * float(np.mean(seconds)),
        "image_size": clutter.image_size,
        "images": images,
    }


def per_object(figures: dict) -> pd.DataFrame:
    """``measure``'s figures as a table: ``object``, ``IoU``, ``found nowhere``; a last row
    ``mean`` (mIoU)."""
    rows = [
        {"object": name, "IoU": iou, "found nowhere": figures["missed"][name]}
        for name, iou in figures["iou"].items()
    ]
    rows.append({"object": "mean", "IoU": figures["miou"], "found nowhere": float("nan")})
    return pd.DataFrame(rows)

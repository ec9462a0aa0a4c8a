"""The segmenter as the servo loop uses it (a benchmark, not a test): the IoU of the masks it
gives for one object per image, and the time per mask, on fresh cluttered renders at the servo
camera's resolution, or on an episodes file's images in a world (SAPIEN or Mitsuba)."""

import time
from collections.abc import Iterable, Iterator

import numpy as np
import pandas as pd

from ..data.segmentation import image_rng, other_objects
from ..masks import MaskPredictor
from ..servo.episodes import load_episodes, resolve_episodes_path
from ..sim.assets import load_objects
from ..sim.clutter import ClutterConfig, ClutterRenderer
from ..sim.mitsuba_scene import PathTracing
from ..sim.worlds import world_per_object

Shot = tuple[int, np.ndarray, np.ndarray, np.ndarray | None]  # object, RGB, true mask, depth


def measure(
    predictor: MaskPredictor,
    images: int,
    seed: int,
    clutter: ClutterConfig,
    asset_root: str | None = None,
) -> dict:
    """Image ``i`` shows object ``i mod objects`` among every other object of the asset root
    (as the banks draw them, from ``seed``); ``score``'s figures."""
    objects = load_objects(predictor.objects, asset_root)
    renderer = ClutterRenderer(objects, other_objects(predictor.objects, asset_root), clutter)

    def shots() -> Iterator[Shot]:
        for index in range(images):
            which = index % len(objects)
            image = renderer.render(which, image_rng(seed, index))
            yield which, image.rgb, image.labels == which + 1, None

    return score(predictor, shots(), clutter.image_size)


def measure_episodes(
    predictor: MaskPredictor,
    episodes_file: str,
    world: str = "sapien",
    tracing: PathTracing = PathTracing(),
    asset_root: str | None = None,
) -> dict:
    """Each episode's target and start image (under its perturbation) rendered in ``world``
    (``sim.worlds``), scored against the world's own mask of the object; ``score``'s
    figures."""
    episodes, config = load_episodes(resolve_episodes_path(episodes_file), None)
    world_of = world_per_object(world, config, asset_root, tracing)
    shown = sorted({e.object_id for e in episodes})
    predictor.check_objects(shown, f"the objects of {episodes_file}")

    def shots() -> Iterator[Shot]:
        for episode in episodes:
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            which = predictor.objects.index(episode.object_id)
            for q, step in ((episode.q_target, None), (episode.q_start, 0)):
                view = scene.render(np.asarray(q), step)
                yield which, view.rgb, view.mask, view.depth

    return score(predictor, shots(), config.image_size)


def score(predictor: MaskPredictor, shots: Iterable[Shot], image_size: int) -> dict:
    """The ``MaskPredictor``'s masks (cleaned, at the image's resolution) of ``shots``: (index
    in ``predictor.objects``, uint8 RGB, true mask, depth or ``None``), off the support surface
    where the depth is given, as the servo loop finds them. Returns IoU per object (summed over
    its images' pixels), their mean over the objects shown, the share of images where the
    object was found nowhere, ms per mask (the first mask, which builds the net, untimed) and,
    where depth was given, ``iou_image_alone`` / ``miou_image_alone``: the masks of the images
    alone."""
    names = predictor.objects
    counts = np.zeros((len(names), 2, 2))  # [with depth, image alone] x [intersection, union]
    missed, shown = np.zeros(len(names)), np.zeros(len(names))
    seconds, with_depth = [], False
    for which, rgb, truth, depth in shots:
        if not seconds:
            predictor.mask(rgb, names[which], depth)
        started = time.perf_counter()
        mask = predictor.mask(rgb, names[which], depth)
        seconds.append(time.perf_counter() - started)
        alone = mask if depth is None else predictor.mask(rgb, names[which])
        with_depth |= depth is not None
        for index, found in enumerate((mask, alone)):
            counts[which, index] += [(found & truth).sum(), (found | truth).sum()]
        missed[which] += not mask.any()
        shown[which] += 1
    seen = [i for i in range(len(names)) if shown[i]]
    iou = counts[..., 0] / np.maximum(counts[..., 1], 1)
    figures = {
        "iou": {names[i]: float(iou[i, 0]) for i in seen},
        "miou": float(iou[seen, 0].mean()),
        "missed": {names[i]: float(missed[i] / shown[i]) for i in seen},
        "ms_per_mask": 1000 * float(np.median(seconds)),
        "ms_per_mask_mean": 1000 * float(np.mean(seconds)),
        "image_size": image_size,
        "images": len(seconds),
    }
    if with_depth:
        figures["iou_image_alone"] = {names[i]: float(iou[i, 1]) for i in seen}
        figures["miou_image_alone"] = float(iou[seen, 1].mean())
    return figures


def per_object(figures: dict) -> pd.DataFrame:
    """``measure``'s figures as a table: ``object``, ``IoU``, ``found nowhere`` (and ``IoU,
    image alone`` where the masks used depth); a last row ``mean`` (mIoU)."""
    rows = [
        {"object": name, "IoU": iou, "found nowhere": figures["missed"][name]}
        for name, iou in figures["iou"].items()
    ]
    rows.append({"object": "mean", "IoU": figures["miou"], "found nowhere": float("nan")})
    if "iou_image_alone" in figures:
        alone = [*figures["iou_image_alone"].values(), figures["miou_image_alone"]]
        for row, iou in zip(rows, alone, strict=True):
            row["IoU, image alone"] = iou
    return pd.DataFrame(rows)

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

    def shots() -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for index in range(images):
            which = index % len(objects)
            image = renderer.render(which, image_rng(seed, index))
            yield which, image.rgb, image.labels == which + 1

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

    def shots() -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for episode in episodes:
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            which = predictor.objects.index(episode.object_id)
            for q, step in ((episode.q_target, None), (episode.q_start, 0)):
                view = scene.render(np.asarray(q), step)
                yield which, view.rgb, view.mask

    return score(predictor, shots(), config.image_size)


def score(
    predictor: MaskPredictor, shots: Iterable[tuple[int, np.ndarray, np.ndarray]], image_size: int
) -> dict:
    """The ``MaskPredictor``'s masks (cleaned, at the image's resolution) of ``shots``: (index
    in ``predictor.objects``, uint8 RGB, true mask). Returns IoU per object (summed over its
    images' pixels), their mean over the objects shown, the share of images where the object
    was found nowhere, and ms per mask (the first mask, which builds the net, untimed)."""
    names = predictor.objects
    counts = np.zeros((len(names), 2))  # intersection, union
    missed, shown = np.zeros(len(names)), np.zeros(len(names))
    seconds = []
    for which, rgb, truth in shots:
        if not seconds:
            predictor.mask(rgb, names[which])
        started = time.perf_counter()
        mask = predictor.mask(rgb, names[which])
        seconds.append(time.perf_counter() - started)
        counts[which] += [(mask & truth).sum(), (mask | truth).sum()]
        missed[which] += not mask.any()
        shown[which] += 1
    seen = [i for i in range(len(names)) if shown[i]]
    iou = counts[:, 0] / np.maximum(counts[:, 1], 1)
    return {
        "iou": {names[i]: float(iou[i]) for i in seen},
        "miou": float(iou[seen].mean()),
        "missed": {names[i]: float(missed[i] / shown[i]) for i in seen},
        "ms_per_mask": 1000 * float(np.median(seconds)),
        "ms_per_mask_mean": 1000 * float(np.mean(seconds)),
        "image_size": image_size,
        "images": len(seconds),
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

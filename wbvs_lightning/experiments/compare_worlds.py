"""The same episode images in both worlds (a benchmark, not a test): SAPIEN's rasteriser and
Mitsuba's path tracer side by side, with how far their geometry agrees (the object's mask,
the depth) and how long a frame takes in each."""

import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..servo.episodes import load_episodes, resolve_episodes_path
from ..sim.assets import load_objects
from ..sim.mitsuba_scene import PathTracing
from ..sim.worlds import WORLDS, make_world


def compare_worlds(
    episodes_file: str,
    episode_ids: list[int],
    out: Path | None = None,
    tracing: PathTracing = PathTracing(),
    asset_root: str | None = None,
    tile_px: int = 192,
) -> pd.DataFrame:
    """For each episode of ``episode_ids``, its target image and its start image (under the
    episode's perturbation) in each world. One row per image: ``episode``, ``object``,
    ``image``, the masks' IoU, the median depth difference where both see a surface (m), the
    largest camera pose difference, each world's seconds for the frame. With ``out``, an image
    (PNG or JPEG by its suffix) of one row per episode, ``tile_px`` a tile: SAPIEN target,
    Mitsuba target, SAPIEN start, Mitsuba start."""
    import cv2

    episodes, config = load_episodes(resolve_episodes_path(episodes_file), None)
    by_id = {e.id: e for e in episodes}
    missing = [i for i in episode_ids if i not in by_id]
    if missing:
        raise ValueError(
            f"{episodes_file} has no episode {missing} (its {len(by_id)} ids run from "
            f"{min(by_id)} to {max(by_id)})"
        )
    rows, strips = [], []
    for episode_id in episode_ids:
        episode = by_id[episode_id]
        asset = load_objects([episode.object_id], asset_root)[0]
        worlds = [make_world(kind, asset, config, asset_root, tracing) for kind in WORLDS]
        for world in worlds:
            world.stage(episode.perturbation)
        tiles = []
        for label, q, step in (("target", episode.q_target, None), ("start", episode.q_start, 0)):
            views, seconds = [], []
            for world in worlds:
                started = time.perf_counter()
                views.append(world.render(np.asarray(q), step))
                seconds.append(time.perf_counter() - started)
            a, b = views
            both = (a.depth > 0) & (b.depth > 0)
            rows.append(
                {
                    "episode": episode_id,
                    "object": episode.object_id,
                    "image": label,
                    "mask_iou": float((a.mask & b.mask).sum() / max((a.mask | b.mask).sum(), 1)),
                    "depth_diff_m": float(np.median(np.abs(a.depth - b.depth)[both])),
                    "pose_diff": float(np.abs(a.T_world_cam - b.T_world_cam).max()),
                    **{f"{kind}_s": s for kind, s in zip(WORLDS, seconds, strict=True)},
                }
            )
            tiles += [
                cv2.resize(v.rgb, (tile_px, tile_px), interpolation=cv2.INTER_AREA) for v in views
            ]
        strips.append(np.concatenate(tiles, axis=1))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out), cv2.cvtColor(np.concatenate(strips, axis=0), cv2.COLOR_RGB2BGR))
    return pd.DataFrame(rows)

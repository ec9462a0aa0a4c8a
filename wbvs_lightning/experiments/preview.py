"""Contact sheet of raw and centred pairs, to see what the model is fed."""

import math
from pathlib import Path

import numpy as np

from ..data.pairs import views_to_pair
from ..data.sources import OnlineSource
from ..recipe import PairConfig, RenderConfig
from ..sim.assets import load_objects


def save_contact_sheet(
    out: Path,
    object_ids: list[str],
    asset_root: str | None,
    image_size: int,
    pairs_per_object: int,
    seed: int,
) -> Path:
    """Render ``pairs_per_object`` wide-baseline pairs per object and save, per pair, the raw
    source and target views and their centred versions, with the relative rotation angle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    assets = load_objects(object_ids, asset_root)
    render = RenderConfig(image_size=image_size)
    source = OnlineSource(assets, render)
    raw_config = PairConfig(centering=False, min_angle_deg=30, max_angle_deg=150)
    centred_config = PairConfig(centering=True, min_angle_deg=30, max_angle_deg=150)
    rows = len(assets) * pairs_per_object
    figure, axes = plt.subplots(rows, 4, figsize=(8, 2.1 * rows), squeeze=False)
    rng = np.random.default_rng(seed)
    titles = ["raw source", "raw target", "centred source", "centred target"]
    for object_index, asset in enumerate(assets):
        for k in range(pairs_per_object):
            row = object_index * pairs_per_object + k
            view_src, view_tar = source.draw_pair(object_index, raw_config, rng)
            raw = views_to_pair(view_src, view_tar, object_index, render, raw_config)
            centred = views_to_pair(view_src, view_tar, object_index, render, centred_config)
            images = [
                raw["image_src"],
                raw["image_tar"],
                centred["image_src"],
                centred["image_tar"],
            ]
            for column, image in enumerate(images):
                axis = axes[row, column]
                axis.imshow(image.permute(1, 2, 0).numpy())
                axis.set_xticks([])
                axis.set_yticks([])
                if row == 0:
                    axis.set_title(titles[column], fontsize=9)
            axes[row, 0].set_ylabel(
                f"{asset.object_id[4:]}\n{math.degrees(float(raw['angle'])):.0f}° / "
                f"{math.degrees(float(centred['angle'])):.0f}°",
                fontsize=8,
            )
    figure.suptitle(
        "SAPIEN pairs: raw (camera rotation) and centred (virtual-camera rotation)", fontsize=9
    )
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=90)
    plt.close(figure)
    return out

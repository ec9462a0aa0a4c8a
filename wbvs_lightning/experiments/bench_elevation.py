"""The learned stage's one-shot error against the cameras' elevation: pairs of the object alone
(the servo camera, 45 deg; the training renders' 0.4-0.6 m; black background, one light), both
cameras in one elevation band, 15-35 deg apart in azimuth, any roll; the rotation error of
``relative_pose`` per object and band (``bench-elevation``)."""

import math

import numpy as np
import pandas as pd
import torch

from ..estimator import load
from ..geometry import look_at_to_pose
from ..recipe import RenderConfig
from ..servo.metrics import pose_errors
from ..sim.assets import load_objects
from ..sim.scene import ObjectRenderer

BANDS_DEG = ((20.0, 40.0), (45.0, 65.0), (70.0, 88.0))
MIN_MASK_PX = 50  # a view showing less of the object is drawn again


def orbit_pose(center: np.ndarray, elevation: float, azimuth: float, radius: float, roll: float):
    """OpenCV ``T_world_cam`` ``(4, 4)`` float64 of a camera ``radius`` m from ``center`` at
    ``elevation`` / ``azimuth`` (rad, world frame, z up), looking at it, rolled by ``roll``."""
    ground = [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth)]
    offset = torch.tensor([*ground, math.sin(elevation)]) * radius
    target = torch.from_numpy(np.asarray(center)).float()
    rolls = torch.tensor([roll], dtype=torch.float32)
    return look_at_to_pose((target + offset)[None], target[None], rolls)[0].double().numpy()


def elevation_errors(
    checkpoint: str,
    objects: list[str],
    bands_deg: tuple[tuple[float, float], ...] = BANDS_DEG,
    pairs: int = 30,
    image_size: int = 384,
    seed: int = 0,
    asset_root: str | None = None,
) -> pd.DataFrame:
    """One row per pair: ``object``, ``band`` (``"low-high"`` deg) and ``rotation_deg``, the
    error of the estimated relative rotation; ``pairs`` pairs per object and band, seeded."""
    if pairs < 1 or not bands_deg or any(not 0 <= low < high <= 90 for low, high in bands_deg):
        raise ValueError(
            f"--pairs={pairs} must be >= 1 and --bands_deg={bands_deg} bands (low, high) "
            "with 0 <= low < high <= 90"
        )
    estimator = load(checkpoint)
    assets = load_objects(objects, asset_root)
    config = RenderConfig(
        image_size=image_size,
        supersample=1,
        randomize_lighting=False,
        max_occluders=0,
        background="black",
    )
    renderer, rng, K = ObjectRenderer(assets, config), np.random.default_rng(seed), config.K.numpy()
    rows = []
    for index, asset in enumerate(assets):
        for low, high in bands_deg:
            done = 0
            while done < pairs:
                elevations = np.radians(rng.uniform(low, high, 2))
                azimuth = rng.uniform(-math.pi, math.pi)
                turn = math.radians(rng.uniform(15, 35)) * rng.choice([-1, 1])
                radii, rolls = rng.uniform(0.4, 0.6, 2), rng.uniform(-math.pi, math.pi, 2)
                T_a = orbit_pose(asset.center, elevations[0], azimuth, radii[0], rolls[0])
                T_b = orbit_pose(asset.center, elevations[1], azimuth + turn, radii[1], rolls[1])
                a, b = renderer.render(index, T_a, rng), renderer.render(index, T_b, rng)
                if min(a.mask.sum(), b.mask.sum()) < MIN_MASK_PX:
                    continue
                distance = float(np.median(a.depth[a.mask]))
                T_a_b = estimator.relative_pose(a.rgb, a.mask, b.rgb, b.mask, K, distance)
                truth = np.linalg.inv(T_a) @ T_b
                rotation, _ = pose_errors(*(torch.from_numpy(T)[None] for T in (T_a_b, truth)))
                band = f"{low:g}-{high:g}"
                rows.append((asset.object_id, band, math.degrees(float(rotation[0]))))
                done += 1
    return pd.DataFrame(rows, columns=["object", "band", "rotation_deg"])


def median_table(errors: pd.DataFrame) -> pd.DataFrame:
    """The median ``rotation_deg`` per object (rows, first-seen order) and band (columns)."""
    table = errors.pivot_table(
        index="object", columns="band", values="rotation_deg", aggfunc="median"
    )
    return table.reindex(index=errors["object"].unique(), columns=errors["band"].unique())

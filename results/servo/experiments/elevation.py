"""An experiment, not part of the package: the learned stage's error against the cameras'
elevation. Pairs of the object alone (the servo camera: 45 deg, 384 px; the training renders'
0.4-0.6 m; black background, one light), both cameras in one elevation band, 15-35 deg apart
in azimuth, any roll; the median rotation error of ``relative_pose`` per object and band.

    M=runs/main_anchor50_seed0/version_0/checkpoints/best.ckpt
    python results/servo/experiments/elevation.py $M
"""

import math
import sys

import numpy as np
import torch

from wbvs_lightning.estimator import load
from wbvs_lightning.geometry import look_at_to_pose
from wbvs_lightning.recipe import DEFAULT_OBJECTS, RenderConfig
from wbvs_lightning.servo.metrics import pose_errors
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.scene import ObjectRenderer

BANDS_DEG = [(20, 40), (45, 65), (70, 88)]
PAIRS = 30  # per object and band


def camera(center: np.ndarray, elevation: float, azimuth: float, radius: float, roll: float):
    direction = [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth)]
    offset = torch.tensor([*direction, math.sin(elevation)]) * radius
    target = torch.from_numpy(center).float()
    rolls = torch.tensor([roll], dtype=torch.float32)
    return look_at_to_pose((target + offset)[None], target[None], rolls)[0].double().numpy()


def main(checkpoint: str) -> None:
    estimator = load(checkpoint)
    objects = load_objects(DEFAULT_OBJECTS)
    config = RenderConfig(
        image_size=384, supersample=1, randomize_lighting=False, max_occluders=0, background="black"
    )
    renderer, rng, K = ObjectRenderer(objects, config), np.random.default_rng(0), config.K.numpy()
    print("| object | " + " | ".join(f"{low}-{high} deg" for low, high in BANDS_DEG) + " |")
    print("|---" * (len(BANDS_DEG) + 1) + "|")
    for index, asset in enumerate(objects):
        medians = []
        for low, high in BANDS_DEG:
            errors = []
            for _ in range(PAIRS):
                elevations = np.radians(rng.uniform(low, high, 2))
                azimuth = rng.uniform(-math.pi, math.pi)
                turn = math.radians(rng.uniform(15, 35)) * rng.choice([-1, 1])
                radii, rolls = rng.uniform(0.4, 0.6, 2), rng.uniform(-math.pi, math.pi, 2)
                T_a = camera(asset.center, elevations[0], azimuth, radii[0], rolls[0])
                T_b = camera(asset.center, elevations[1], azimuth + turn, radii[1], rolls[1])
                a, b = renderer.render(index, T_a, rng), renderer.render(index, T_b, rng)
                if a.mask.sum() < 50 or b.mask.sum() < 50:
                    continue
                distance = float(np.median(a.depth[a.mask]))
                T_a_b = estimator.relative_pose(a.rgb, a.mask, b.rgb, b.mask, K, distance)
                truth = np.linalg.inv(T_a) @ T_b
                rotation, _ = pose_errors(*(torch.from_numpy(T)[None] for T in (T_a_b, truth)))
                errors.append(math.degrees(float(rotation[0])))
            medians.append(f"{np.median(errors):.1f}")
        print(f"| {asset.object_id} | " + " | ".join(medians) + " |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1])

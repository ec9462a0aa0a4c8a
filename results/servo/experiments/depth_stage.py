"""An experiment, not part of the package: a `depth` fine stage (point-to-plane ICP of the
object's two depth surfaces) between the features and the photometric stage.

    python results/servo/experiments/depth_stage.py servo --controller ours+vs --ckpt $M \
        --episodes ycb6_cns.json --fine features+depth+photometric --out <folder>

(the arguments after the script's name are `python -m wbvs_lightning`'s). Measured in
`results/servo/README.md`, section "CNS episode 29"; not kept.
"""

import math
import sys

import numpy as np
import torch
from scipy.spatial import cKDTree

from wbvs_lightning.cli import main
from wbvs_lightning.geometry import (
    axis_angle_to_matrix,
    rotation_angle,
    rotation_translation_to_transform,
)
from wbvs_lightning.servo.fine import (
    FeatureStage,
    FineStage,
    PhotometricStage,
    StageChain,
    TargetCache,
    _move,
    fine_stage,
    surface_samples,
)


@fine_stage("depth")
class DepthStage(FineStage):
    """The target's surface samples, from the two surfaces' centroids aligned, paired with
    their nearest current samples (a gate of 2 cm, then three robust spreads, at least
    `inlier_m`), moved by Gauss-Newton on the point-to-plane distances (rotations about the
    pairs' centroid). Acts where a share `min_share` of the target's samples lies within
    `inlier_m` of the current surface once aligned and the fit holds all six degrees of
    freedom; settled while that share already holds where the camera is."""

    name = "depth"

    def __init__(self, K, min_share=0.6, inlier_m=0.003, min_conditioning=0.01) -> None:
        self.K = np.asarray(K, dtype=np.float64)
        self.min_share, self.inlier_m, self.min_conditioning = min_share, inlier_m, min_conditioning
        self.target_surface = TargetCache(lambda view: surface_samples(view, self.K, 1500))
        self.share = 0.0
        self.reset()

    def reset(self) -> None:
        self.settled = self.doubtful = False

    def set_intrinsics(self, K) -> None:
        super().set_intrinsics(K)
        self.target_surface.clear()

    def _share(self, tree, moved) -> float:
        distance, _ = tree.query(moved, distance_upper_bound=self.inlier_m)
        return float(np.isfinite(distance).mean())

    def relative_pose(self, current, target):
        source, _ = self.target_surface(target)
        points, normals = surface_samples(current, self.K, 3000)
        self.share = 0.0
        if len(source) < 50 or len(points) < 50:
            return None
        tree = cKDTree(points)
        here = self._share(tree, source)
        T = np.eye(4)
        T[:3, 3] = points.mean(0) - source.mean(0)
        gate = 0.02
        for iteration in range(30):
            moved = source @ T[:3, :3].T + T[:3, 3]
            distance, index = tree.query(moved, distance_upper_bound=gate)
            paired = np.isfinite(distance)
            if paired.sum() < 50:
                return None
            p, q, n = moved[paired], points[index[paired]], normals[index[paired]]
            residual = ((p - q) * n).sum(1)
            centre = p.mean(0)
            radius = max(float(np.sqrt(((p - centre) ** 2).sum(1).mean())), 1e-6)
            rows = np.concatenate([n, np.cross((p - centre) / radius, n)], 1)
            hessian = rows.T @ rows / len(rows)
            step = -np.linalg.solve(hessian + 1e-12 * np.eye(6), rows.T @ residual / len(rows))
            rotation = axis_angle_to_matrix(torch.from_numpy(step[3:] / radius)).numpy()
            shift = centre + step[:3] - rotation @ centre
            T = (
                rotation_translation_to_transform(
                    torch.from_numpy(rotation), torch.from_numpy(shift)
                ).numpy()
                @ T
            )
            if iteration >= 2:
                gate = max(3 * 1.4826 * float(np.median(np.abs(residual))), self.inlier_m)
            if np.abs(step).max() < 1e-7:
                break
        eigenvalues = np.linalg.eigvalsh(hessian)
        self.share = self._share(tree, source @ T[:3, :3].T + T[:3, 3])
        if self.share < self.min_share or eigenvalues[0] < self.min_conditioning * eigenvalues[-1]:
            return None
        self.settled = here >= self.min_share
        return torch.from_numpy(T)

    def next_camera_pose(self, current, target):
        self.settled = self.doubtful = False
        T_cur_tar = self.relative_pose(current, target)
        if T_cur_tar is None:
            return None
        small = (
            float(T_cur_tar[:3, 3].norm()) < 0.01
            and math.degrees(float(rotation_angle(T_cur_tar[:3, :3]))) < 1.0
        )
        self.doubtful = small and not self.settled
        return _move(current, T_cur_tar)


@fine_stage("features+depth+photometric")
def features_depth_photometric(K) -> StageChain:
    return StageChain(FeatureStage(K), DepthStage(K), PhotometricStage(K))


if __name__ == "__main__":
    sys.argv = ["wbvs_lightning", *sys.argv[1:]]
    main()

"""Image-based visual servoing, the paper's baseline."""

import numpy as np
import torch

from ...geometry import axis_angle_to_matrix, rotation_translation_to_transform
from ...geometry.depth import points_to_interaction
from ...recipe import View
from .base import FineStage, fine_stage, move_in_camera, object_distance
from .matching import SiftMatcher


@fine_stage("ibvs")
class IBVSStage(FineStage):
    """Image-based visual servoing (Chaumette and Hutchinson 2006), the paper's baseline: SIFT
    matches on the object filtered by a RANSAC homography drive the camera with
    ``v = -gain L^+ e`` (the interaction matrix ``L`` at a constant depth, the object's median
    depth in the current view); the twist is applied for one unit of time."""

    name = "ibvs"

    def __init__(
        self, K: np.ndarray, gain: float = 0.5, min_matches: int = 6, ratio: float = 0.75
    ) -> None:
        self.K = np.asarray(K, dtype=np.float64)
        self.gain, self.min_matches = gain, min_matches
        # as in the paper: SIFT on the image as it is, a far object not enlarged
        self.matcher = SiftMatcher(ratio, contrast_threshold=0.04, min_object_px=0)

    def matches(self, current: View, target: View) -> tuple[np.ndarray, np.ndarray] | None:
        """Inlier pixel pairs ``(N, 2)`` current, target; ``None`` if too few."""
        import cv2

        points_current, points_target = self.matcher.match(current, target)
        if len(points_current) < self.min_matches:
            return None
        _, inliers = cv2.findHomography(points_current, points_target, cv2.RANSAC, 3.0)
        if inliers is None or inliers.sum() < self.min_matches:
            return None
        keep = inliers.ravel().astype(bool)
        return points_current[keep], points_target[keep]

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        depth = object_distance(current)
        found = self.matches(current, target)
        if depth is None or found is None:
            return None
        focal, center = self.K[0, 0], self.K[:2, 2]
        x, y = ((found[0] - center) / focal).T
        error = ((found[0] - found[1]) / focal).reshape(-1)
        interaction = points_to_interaction(x, y, np.full_like(x, 1.0 / depth)).reshape(-1, 6)
        velocity = -self.gain * np.linalg.pinv(interaction) @ error
        rotation = axis_angle_to_matrix(torch.from_numpy(velocity[3:]).double())
        step = rotation_translation_to_transform(rotation, torch.from_numpy(velocity[:3]).double())
        return move_in_camera(current, step)

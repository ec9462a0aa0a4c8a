"""The features stage: SIFT matches on the object, aligned in 3D with both depth images."""

import math

import numpy as np
import torch

from ...geometry import points_to_rigid_transform, rotation_angle, rotation_translation_to_transform
from ...geometry.depth import depth_to_surface_samples, pixels_to_points
from ...recipe import View
from .alignment import joint_alignment
from .base import FineStage, TargetCache, fine_stage, move_in_camera
from .matching import SiftMatcher


@fine_stage("features")
class FeatureStage(FineStage):
    """SIFT matches on the object, back-projected with the current and the target depth images,
    aligned in 3D: RANSAC over 3-point Kabsch fits, a Kabsch refit on the inliers, then the
    reprojection error of the target's inlier points in the current image minimised, gives
    ``T_cur_tar`` and so the target camera pose. With ``depth_sigma_m > 0`` that fit is then
    refined jointly with the target's depth surface (``surface_points`` samples) against the
    current depth (``joint_alignment``): near the target a turn about a small object moves its
    matched pixels by about a pixel a degree, and under a changed light the matches themselves
    shift by that much, where the surface's depth does not. It acts only on evidence: at least
    ``min_inliers`` inliers within ``inlier_m`` metres, a share ``min_inlier_share`` of the
    matches; otherwise ``None``.

    Convergence is checked on the image, not on the estimate: the stage is ``settled`` (its
    small move may end the episode) only while the inliers' pixels in the current and the
    target image lie within ``settle_px`` of each other (median, at 384 px; scaled with the
    image width). A small estimated move (under ``doubt_m`` and ``doubt_deg``) that the image
    contradicts is a wrong estimate (matches on a small or flat patch, depth off at edges):
    the stage marks it ``doubtful``, so that the next stage of a chain refines from there
    (``small``: whether the last move was under those thresholds). SIFT keeps keypoints down to
    ``contrast_threshold`` (OpenCV's, 0.04 by default): on a plain face 0.01 keeps several times
    the inliers of 0.02 (a mustard bottle from above, CNS episode 27: about 98 against 10-25)."""

    name = "features"

    def __init__(
        self,
        K: np.ndarray,
        min_inliers: int = 8,
        min_inlier_share: float = 0.25,
        inlier_m: float = 0.005,
        ratio: float = 0.8,
        contrast_threshold: float = 0.01,
        iterations: int = 256,
        seed: int = 0,
        settle_px: float = 1.0,
        doubt_m: float = 0.01,
        doubt_deg: float = 1.0,
        depth_sigma_m: float = 0.002,
        pixel_sigma: float = 1.0,
        surface_points: int = 3000,
    ) -> None:
        if depth_sigma_m < 0 or pixel_sigma <= 0 or surface_points < 1:
            raise ValueError(
                f"features stage: depth_sigma_m={depth_sigma_m} must be >= 0 (0: no depth "
                f"refinement), pixel_sigma={pixel_sigma} > 0 and surface_points={surface_points}"
                " >= 1"
            )
        self.K = np.asarray(K, dtype=np.float64)
        self.depth_sigma_m, self.pixel_sigma = depth_sigma_m, pixel_sigma
        self.surface_points = surface_points
        self.target_surface = TargetCache(self._surface)
        self.min_inliers, self.min_inlier_share = min_inliers, min_inlier_share
        self.inlier_m, self.iterations, self.seed = inlier_m, iterations, seed
        self.settle_px, self.doubt_m, self.doubt_deg = settle_px, doubt_m, doubt_deg
        self.matcher = SiftMatcher(ratio, contrast_threshold)
        self.inliers = 0  # of the last estimate, for reports and tests
        self.reset()

    def reset(self) -> None:
        self.pixel_offset = math.inf  # median inlier offset (px at 384) between the two images
        self.settled = self.doubtful = self.small = False

    def set_intrinsics(self, K: np.ndarray) -> None:
        super().set_intrinsics(K)
        self.target_surface.clear()  # its points were back-projected with the old K

    def _surface(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        return depth_to_surface_samples(view.depth, view.mask, self.K, self.surface_points)

    def relative_pose(self, current: View, target: View) -> torch.Tensor | None:
        """``T_cur_tar`` ``(4, 4)`` float64, or ``None`` without enough 3D-consistent matches."""
        pixels_current, pixels_target = self.matcher.match(current, target)
        points_current, valid_current = pixels_to_points(
            pixels_current, current.depth, current.mask, self.K
        )
        points_target, valid_target = pixels_to_points(
            pixels_target, target.depth, target.mask, self.K
        )
        valid = valid_current & valid_target
        self.inliers = 0
        if valid.sum() < max(self.min_inliers, 3):
            return None
        a = torch.from_numpy(points_current[valid])
        b = torch.from_numpy(points_target[valid])
        generator = torch.Generator().manual_seed(self.seed)
        samples = torch.stack(
            [torch.randperm(len(a), generator=generator)[:3] for _ in range(self.iterations)]
        )
        candidates = points_to_rigid_transform(a[samples], b[samples])
        inliers = self._inliers(candidates, a, b)
        best = inliers[inliers.sum(1).argmax()]
        for _ in range(2):  # refit on the inliers, then recount
            if best.sum() < 3:
                return None
            transform = points_to_rigid_transform(a[best], b[best])
            best = self._inliers(transform[None], a, b)[0]
        self.inliers = int(best.sum())
        if self.inliers < self.min_inliers or self.inliers < self.min_inlier_share * len(a):
            return None
        inliers = best.numpy()
        offsets = pixels_current[valid][inliers] - pixels_target[valid][inliers]
        scale = 384.0 / current.rgb.shape[1]
        self.pixel_offset = float(np.median(np.linalg.norm(offsets, axis=1))) * scale
        self.settled = self.pixel_offset < self.settle_px
        matched_target, matched_pixels = b[best].numpy(), pixels_current[valid][inliers]
        T_cur_tar = self._reprojection_fit(transform, matched_target, matched_pixels)
        if self.depth_sigma_m == 0:
            return T_cur_tar
        refined, _ = joint_alignment(
            T_cur_tar.numpy(),
            self.target_surface(target),
            current,
            self.K,
            matched_target,
            matched_pixels.astype(np.float64),
            self.depth_sigma_m,
            self.pixel_sigma,
        )
        return torch.from_numpy(refined)

    def _reprojection_fit(
        self, T_a_b: torch.Tensor, points_b: np.ndarray, pixels_a: np.ndarray
    ) -> torch.Tensor:
        """``T_a_b`` refined to minimise the reprojection error of frame ``b``'s 3D points in
        image ``a`` (Levenberg-Marquardt from the 3D fit): image positions are more precise
        than depths."""
        import cv2

        rvec, _ = cv2.Rodrigues(T_a_b[:3, :3].numpy())
        tvec = T_a_b[:3, 3].numpy().reshape(3, 1).copy()
        ok, rvec, tvec = cv2.solvePnP(
            points_b, pixels_a.astype(np.float64), self.K, None, rvec, tvec, True
        )
        if not ok:
            return T_a_b
        rotation = torch.from_numpy(cv2.Rodrigues(rvec)[0])
        return rotation_translation_to_transform(rotation, torch.from_numpy(tvec.reshape(3)))

    def _inliers(self, transforms: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        predicted = b @ transforms[:, :3, :3].transpose(1, 2) + transforms[:, None, :3, 3]
        return (predicted - a).norm(dim=-1) < self.inlier_m

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        self.settled = self.doubtful = self.small = False
        T_cur_tar = self.relative_pose(current, target)
        if T_cur_tar is None:
            return None
        self.small = (
            float(T_cur_tar[:3, 3].norm()) < self.doubt_m
            and math.degrees(float(rotation_angle(T_cur_tar[:3, :3]))) < self.doubt_deg
        )
        self.doubtful = self.small and not self.settled  # the image says the camera is not there
        return move_in_camera(current, T_cur_tar)

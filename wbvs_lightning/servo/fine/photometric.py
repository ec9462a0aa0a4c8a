"""Photometric direct visual servoing on the object's region."""

import math

import numpy as np
import torch

from ...geometry import twist_to_transform
from ...geometry.depth import points_to_interaction
from ...recipe import View
from .base import FineStage, TargetCache, fine_stage, move_in_camera, object_distance


@fine_stage("photometric")
class PhotometricStage(FineStage):
    """Photometric direct visual servoing (Collewet and Marchand 2011) on the object's region.

    Both views are reduced to ``image_size`` px grey levels and blurred, coarse to fine, by half
    the pixel offset of the two object masks (between ``blur_px`` and ``max_blur_px``). The
    error is ``e = I - I*`` on the pixels of the target's or the current object mask (dilated); each
    pixel's interaction row is ``-(grad I)^T L_x`` with ``L_x`` the point interaction matrix at
    the pixel's depth, averaged between the current and the target image (the ESM form, which
    widens the basin); both images are normalised to zero mean and unit spread on that region
    first, so a changed light does not read as motion. One look gives one Levenberg-Marquardt step
    ``v = -(H + mu diag H)^-1 L^T e`` with ``H = L^T L``, as a camera twist for unit time; ``mu``
    is halved when the mean squared error fell since the last look and doubled when it rose.
    ``settled`` (may end the episode) only while the error falls at the finest blur. ``None``
    when the masks overlap too little (intersection over union below ``min_overlap``)."""

    name = "photometric"
    local = True

    def __init__(
        self,
        K: np.ndarray,
        image_size: int = 256,
        blur_px: float = 1.0,
        mu: float = 0.01,
        min_overlap: float = 0.3,
        dilate_px: int = 4,
        max_blur_px: float = 8.0,
    ) -> None:
        self.K = np.asarray(K, dtype=np.float64)
        self.image_size, self.blur_px, self.max_blur_px = image_size, blur_px, max_blur_px
        self.mu0, self.min_overlap, self.dilate_px = mu, min_overlap, dilate_px
        self.target_image = TargetCache(self._prepare)
        self.reset()

    def reset(self) -> None:
        self.mu, self.last_cost, self.settled = self.mu0, math.inf, False

    def set_intrinsics(self, K: np.ndarray) -> None:
        super().set_intrinsics(K)
        self.target_image.clear()  # its focal length and centre were the old K's

    def _prepare(self, view: View) -> dict[str, np.ndarray]:
        """Grey image, mask and depth (the object's median where nothing is drawn) at
        ``image_size``."""
        import cv2

        size = self.image_size
        gray = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255
        gray = cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)
        mask = cv2.resize(view.mask.astype(np.uint8), (size, size), cv2.INTER_NEAREST) > 0
        depth = cv2.resize(view.depth, (size, size), interpolation=cv2.INTER_NEAREST)
        fallback = object_distance(view) or 1.0
        depth = np.where(depth > 0, depth, fallback).astype(np.float64)
        focal = self.K[0, 0] * size / view.rgb.shape[1]
        center = self.K[:2, 2] * size / view.rgb.shape[1]
        return {"gray": gray, "mask": mask, "depth": depth, "focal": focal, "center": center}

    @staticmethod
    def _smoothed(image: dict[str, np.ndarray], blur_px: float) -> dict[str, np.ndarray]:
        """The grey image blurred by ``blur_px`` and its gradients (grey levels per normalised
        image unit)."""
        import cv2

        gray = cv2.GaussianBlur(image["gray"], (0, 0), blur_px)
        gradient = [cv2.Sobel(gray, cv2.CV_64F, *d, ksize=3) / 8 for d in ((1, 0), (0, 1))]
        return {
            **image,
            "gray": gray.astype(np.float64),
            "gradient": np.stack(gradient, -1) * image["focal"],
        }

    @staticmethod
    def _normalised(image: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
        """Grey levels (and gradients) at zero mean and unit spread over ``rows``: a light
        that scales or shifts the intensities leaves the error unchanged."""
        values = image["gray"][rows]
        mean, spread = values.mean(), max(float(values.std()), 1e-6)
        return {
            **image,
            "gray": (image["gray"] - mean) / spread,
            "gradient": image["gradient"] / spread,
        }

    def _interaction(self, image: dict[str, np.ndarray], x, y, rows) -> np.ndarray:
        """``(N, 6)`` photometric interaction rows ``-(I_x L_x + I_y L_y)`` at normalised
        coordinates ``x``, ``y`` of the selected pixels ``rows``."""
        gradient = image["gradient"][rows]
        L = points_to_interaction(x, y, 1.0 / image["depth"][rows])
        return -(gradient[:, :, None] * L).sum(1)

    def cost(self, current: View, target: View) -> float | None:
        """The mean squared error of the two normalised images on this look's region and blur
        (``None`` where the masks overlap too little), the stage's state unchanged: near 0 where
        the object looks the same up to a gain and an offset, so that the images' brightness
        differences are motion (as photometric servoing assumes), not light."""
        linearised = self._linearised(current, target)
        return None if linearised is None else linearised[0]

    def _linearised(
        self, current: View, target: View
    ) -> tuple[float, float, np.ndarray, np.ndarray] | None:
        """The cost, the blur (px), the interaction rows ``(N, 6)`` and the error ``(N,)`` on
        the region of both masks (dilated), or ``None`` where they overlap too little."""
        import cv2

        now, goal = self._prepare(current), self.target_image(target)
        union, overlap = now["mask"] | goal["mask"], now["mask"] & goal["mask"]
        if not overlap.any() or overlap.sum() < self.min_overlap * union.sum():
            return None
        # coarse to fine: blur by half the offset of the two objects, so the basin covers it
        offset = np.linalg.norm(
            np.argwhere(now["mask"]).mean(0) - np.argwhere(goal["mask"]).mean(0)
        )
        blur = float(np.clip(0.5 * offset, self.blur_px, self.max_blur_px))
        now, goal = self._smoothed(now, blur), self._smoothed(goal, blur)
        kernel = np.ones((2 * self.dilate_px + 1,) * 2, np.uint8)
        rows = cv2.dilate(union.astype(np.uint8), kernel) > 0
        v, u = np.nonzero(rows)
        x = (u + 0.5 - goal["center"][0]) / goal["focal"]
        y = (v + 0.5 - goal["center"][1]) / goal["focal"]
        now, goal = self._normalised(now, rows), self._normalised(goal, rows)
        interaction = 0.5 * (
            self._interaction(now, x, y, rows) + self._interaction(goal, x, y, rows)
        )
        error = now["gray"][rows] - goal["gray"][rows]
        return float(error @ error) / len(error), blur, interaction, error

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        linearised = self._linearised(current, target)
        if linearised is None:
            return None
        cost, blur, interaction, error = linearised
        self.settled = cost < self.last_cost and blur <= self.blur_px
        self.mu = self.mu * 0.5 if cost < self.last_cost else self.mu * 2.0
        self.last_cost = cost
        hessian = interaction.T @ interaction
        velocity = -np.linalg.solve(
            hessian + self.mu * np.diag(np.diag(hessian)), interaction.T @ error
        )
        return move_in_camera(current, twist_to_transform(torch.from_numpy(velocity)))

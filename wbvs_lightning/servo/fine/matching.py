"""SIFT keypoints on the object and Lowe-ratio matches between a current and a target view."""

import numpy as np

from ...recipe import View
from .base import TargetCache


class SiftMatcher:
    """SIFT keypoints on the (dilated) object mask and Lowe-ratio matches between two views.
    An object seen small (far away) is cut out and enlarged until it spans ``min_object_px``
    (at most ``max_zoom`` times), so that it gives keypoints at all; they are mapped back to
    the full image."""

    def __init__(
        self,
        ratio: float,
        contrast_threshold: float,
        min_object_px: int = 160,
        max_zoom: float = 3.0,
    ) -> None:
        import cv2

        self.ratio = ratio
        self.min_object_px, self.max_zoom = min_object_px, max_zoom
        self.sift = cv2.SIFT_create(contrastThreshold=contrast_threshold)
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        self.target_features = TargetCache(self.features)

    def features(self, view: View) -> tuple[np.ndarray, np.ndarray | None]:
        """Keypoint pixels ``(N, 2)`` in the package convention and descriptors ``(N, 128)``."""
        import cv2

        gray = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2GRAY)
        mask = cv2.dilate(view.mask.astype(np.uint8) * 255, np.ones((5, 5), np.uint8))
        rows, columns = np.nonzero(mask)
        if not len(rows):
            return np.zeros((0, 2), np.float32), None
        extent = max(rows.max() - rows.min(), columns.max() - columns.min()) + 1
        zoom = float(np.clip(self.min_object_px / extent, 1.0, self.max_zoom))
        if zoom == 1.0:
            keys, descriptors = self.sift.detectAndCompute(gray, mask)
            return sift_keypoints(keys), descriptors
        pad = 8
        top, left = max(rows.min() - pad, 0), max(columns.min() - pad, 0)
        bottom = min(rows.max() + pad + 1, gray.shape[0])
        right = min(columns.max() + pad + 1, gray.shape[1])
        size = (round((right - left) * zoom), round((bottom - top) * zoom))
        crop = cv2.resize(gray[top:bottom, left:right], size, interpolation=cv2.INTER_CUBIC)
        crop_mask = cv2.resize(mask[top:bottom, left:right], size, interpolation=cv2.INTER_NEAREST)
        keys, descriptors = self.sift.detectAndCompute(crop, crop_mask)
        # resize maps pixel centres (package convention, +0.5) by the exact scale per axis
        scale = np.array([size[0] / (right - left), size[1] / (bottom - top)], np.float32)
        pixels = sift_keypoints(keys) / scale + np.array([left, top], np.float32)
        return pixels.astype(np.float32), descriptors

    def match(self, current: View, target: View) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixels ``(M, 2)`` in the current and the target view (``M`` may be 0)."""
        points_current, desc_current = self.features(current)
        points_target, desc_target = self.target_features(target)
        if (
            desc_current is None
            or desc_target is None
            or min(len(desc_current), len(desc_target)) < 2
        ):
            return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
        pairs = [
            p[0]
            for p in self.matcher.knnMatch(desc_current, desc_target, k=2)
            if len(p) == 2 and p[0].distance < self.ratio * p[1].distance
        ]
        index_current = np.array([m.queryIdx for m in pairs], dtype=np.int64)
        index_target = np.array([m.trainIdx for m in pairs], dtype=np.int64)
        return points_current[index_current], points_target[index_target]


def sift_keypoints(keys) -> np.ndarray:
    # OpenCV keypoints sit on integer pixel centres; the package's pixel centres are at +0.5
    return np.array([k.pt for k in keys], dtype=np.float32).reshape(-1, 2) + 0.5

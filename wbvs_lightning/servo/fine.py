"""Fine stages: classical visual servoing on the full wrist-camera views (RGB, mask, depth).

Each stage maps the current and the target view to the camera pose to move to next (OpenCV
camera, world frame), or ``None`` when it cannot see enough to act; a hybrid controller then
falls back to its coarse stage. Pixel centres follow ``geometry.camera`` (``+0.5``); OpenCV
keypoints sit on integer centres and are shifted once, in ``_keypoints``.

- ``FeatureStage``: SIFT matches on the object, back-projected with both depth images, aligned
  in 3D by RANSAC + Kabsch and refined on the reprojection error jointly with the object's depth
  surface (``joint_alignment``; position-based servoing on matched points; ``ours+vs`` ships
  it).
- ``PhotometricStage``: photometric direct visual servoing (Collewet and Marchand 2011): the
  error is the intensity difference on the object's region, the interaction matrix comes from
  image gradients and depth, and each look takes one Levenberg-Marquardt step.
- ``IBVSStage``: the paper's IBVS baseline, SIFT matches filtered by a RANSAC homography and
  ``v = -gain L^+ e`` at a constant depth.
- ``StageChain``: stages tried in order (``features+photometric``).
"""

import math
from collections.abc import Callable

import numpy as np
import torch

from ..geometry import (
    axis_angle_to_matrix,
    points_to_rigid_transform,
    rotation_angle,
    rotation_translation_to_transform,
    twist_to_transform,
)
from ..recipe import View

# name -> factory of a fine stage from the camera's K; filled by @fine_stage where each is defined
FINE_STAGES: dict[str, Callable[[np.ndarray], "FineStage"]] = {}


def fine_stage(name: str):
    """Register a fine stage (a class or factory taking ``K``) under ``name``."""

    def register(factory):
        FINE_STAGES[name] = factory
        return factory

    return register


def object_distance(view: View) -> float | None:
    """Median depth (m) of the visible object where the depth is valid (> 0), or ``None`` if
    it is not seen with depth."""
    depth = view.depth[view.mask]
    depth = depth[depth > 0]
    return float(np.median(depth)) if len(depth) else None


def point_interaction(x: np.ndarray, y: np.ndarray, inverse_depth: np.ndarray) -> np.ndarray:
    """``(N, 2, 6)`` interaction matrices of image points at normalised coordinates ``(N,)``
    and inverse depths: ``d(x, y)/dt = L [v, w]`` for the camera's twist in its own frame."""
    zero = np.zeros_like(x)
    rows_x = np.stack([-inverse_depth, zero, x * inverse_depth, x * y, -(1 + x * x), y], -1)
    rows_y = np.stack([zero, -inverse_depth, y * inverse_depth, 1 + y * y, -x * y, -x], -1)
    return np.stack([rows_x, rows_y], 1)


def _move(current: View, T_cur_next: torch.Tensor) -> np.ndarray:
    """``T_world_next`` (float32 numpy) from a move ``T_cur_next`` in the current camera frame."""
    return (torch.from_numpy(current.T_world_cam).double() @ T_cur_next.double()).float().numpy()


class FineStage:
    """A fine stage: ``next_camera_pose`` from the current and the target view, or ``None``."""

    name = "fine"
    settled = True  # whether a small move of this stage's may end the episode
    doubtful = False  # whether the stage distrusts its last move (a chain then tries the next)
    # whether its move is a linearisation that holds only near the target, with no evidence of
    # how far that is (a hybrid then lets it act only where the camera is known to be near)
    local = False
    K: np.ndarray  # the (3, 3) camera matrix it believes

    def reset(self) -> None:
        """Forget the last episode."""

    def set_intrinsics(self, K: np.ndarray) -> None:
        self.K = np.asarray(K, dtype=np.float64)

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        raise NotImplementedError


class TargetCache:
    """One value per target view: the target stays the same object for a whole episode."""

    def __init__(self, make) -> None:
        self.make, self.key, self.value = make, None, None

    def __call__(self, view: View):
        if self.key is not view:
            self.key, self.value = view, self.make(view)
        return self.value

    def clear(self) -> None:
        """Forget the value (it depended on something else that changed, e.g. ``K``)."""
        self.key = self.value = None


class _SiftMatcher:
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
            return _keypoints(keys), descriptors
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
        pixels = _keypoints(keys) / scale + np.array([left, top], np.float32)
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


def _keypoints(keys) -> np.ndarray:
    # OpenCV keypoints sit on integer pixel centres; the package's pixel centres are at +0.5
    return np.array([k.pt for k in keys], dtype=np.float32).reshape(-1, 2) + 0.5


SMOOTH_DEPTH_M = 0.005


OUTLINE_PX = 1  # the object's depth is trusted this far inside its mask's outline


def depth_interior(view: View, outline_px: int = OUTLINE_PX) -> np.ndarray:
    """``(H, W)`` bool: the object's pixels with depth, at least ``outline_px`` inside its mask
    (the image's border is no outline). A mask's outline mixes the object's depth with what
    lies behind it, and a predicted mask's outline may lie off the object."""
    import cv2

    on_object = view.mask & (view.depth > 0)
    if outline_px <= 0:
        return on_object
    kernel = np.ones((2 * outline_px + 1, 2 * outline_px + 1), np.uint8)
    return cv2.erode(on_object.astype(np.uint8), kernel) > 0


def back_project(view: View, pixels: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``(N, 3)`` of ``(N, 2)`` pixels from the view's depth, and which of
    them lie on the object (``depth_interior``: inside the mask's outline, with depth). The
    depth is interpolated bilinearly between the four nearest pixel centres where they all
    lie on the object within ``SMOOTH_DEPTH_M`` of each other (a keypoint sits between
    pixels), else taken at the pixel itself."""
    height, width = view.depth.shape
    columns = np.clip(pixels[:, 0].astype(np.int64), 0, width - 1)
    rows = np.clip(pixels[:, 1].astype(np.int64), 0, height - 1)
    depth = view.depth[rows, columns].astype(np.float64)
    interior = depth_interior(view)
    valid = interior[rows, columns]
    x = np.clip(pixels[:, 0] - 0.5, 0, width - 1.001)
    y = np.clip(pixels[:, 1] - 0.5, 0, height - 1.001)
    left, top = x.astype(np.int64), y.astype(np.int64)
    corners = [(top + dy, left + dx) for dy in (0, 1) for dx in (0, 1)]
    near = np.stack([view.depth[r, c] for r, c in corners], 1).astype(np.float64)
    on_object = np.stack([interior[r, c] for r, c in corners], 1).all(1)
    smooth = on_object & (near.max(1) - near.min(1) < SMOOTH_DEPTH_M)
    fx, fy = (x - left)[:, None], (y - top)[:, None]
    weights = np.concatenate([(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx], 1)
    depth = np.where(valid & smooth, (weights * near).sum(1), depth)
    rays = np.concatenate([pixels, np.ones((len(pixels), 1))], 1) @ np.linalg.inv(K).T
    return rays * depth[:, None], valid


def depth_to_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` camera-frame points of a depth image ``(H, W)`` (metres along the optical
    axis) at the pixel centres (``+0.5``)."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    pixels = np.stack([u, v, np.ones_like(u)], -1)
    return (pixels @ np.linalg.inv(K).T) * depth[..., None]


def depth_to_normals(
    view: View, K: np.ndarray, smooth_px: int = 5, step_px: int = 2, max_slope: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame unit normals ``(H, W, 3)`` of the object's surface, facing the camera, and
    where they hold ``(H, W)`` bool. They come from the object's depth averaged over
    ``smooth_px`` (a noisy sensor still gives the surface's orientation), by central
    differences ``step_px`` apart; they hold where that whole neighbourhood lies on the object
    with depth and the depth changes by at most ``max_slope`` times the sideways distance
    (steeper is a depth edge, or a surface seen too obliquely to trust)."""
    import cv2

    on_object = depth_interior(view)
    window, outside = (smooth_px, smooth_px), cv2.BORDER_CONSTANT  # beyond the image: no object
    weight = cv2.blur(on_object.astype(np.float64), window, borderType=outside)
    depth = cv2.blur(np.where(on_object, view.depth, 0.0), window, borderType=outside)
    full = weight > 0.999
    points = depth_to_points(np.where(full, depth / np.maximum(weight, 1e-9), 0.0), K)
    s = step_px
    along_x, along_y = np.zeros_like(points), np.zeros_like(points)
    along_x[:, s:-s] = points[:, 2 * s :] - points[:, : -2 * s]
    along_y[s:-s] = points[2 * s :] - points[: -2 * s]
    valid = np.zeros(full.shape, dtype=bool)
    valid[s:-s, s:-s] = (
        full[s:-s, s:-s]
        & full[s:-s, 2 * s :]
        & full[s:-s, : -2 * s]
        & full[2 * s :, s:-s]
        & full[: -2 * s, s:-s]
    )
    sideways = 2 * s * points[..., 2] / K[0, 0]
    valid &= np.maximum(np.abs(along_x[..., 2]), np.abs(along_y[..., 2])) < max_slope * sideways
    normals = np.cross(along_x, along_y)
    length = np.linalg.norm(normals, axis=-1)
    valid &= length > 0
    normals /= np.maximum(length, 1e-12)[..., None]
    normals *= np.where((normals * points).sum(-1, keepdims=True) > 0, -1.0, 1.0)
    return normals, valid


def surface_samples(
    view: View, K: np.ndarray, count: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` points ``(N, 3)`` of the object's depth surface, camera frame, with their
    normals ``(N, 3)``, drawn evenly at random (seeded) from where the normals hold."""
    normals, valid = depth_to_normals(view, K)
    rows, columns = np.nonzero(valid)
    if len(rows) > count:
        keep = np.random.default_rng(seed).choice(len(rows), count, replace=False)
        rows, columns = rows[keep], columns[keep]
    points = depth_to_points(view.depth.astype(np.float64), K)
    return points[rows, columns], normals[rows, columns]


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(N, 2)`` pixels of ``(N, 3)`` camera-frame points."""
    return points[:, :2] / points[:, 2:3] @ K[:2, :2].T + K[:2, 2]


def _point_jacobian(points: np.ndarray) -> np.ndarray:
    """``(N, 3, 6)``: how points move under a small twist ``[v, w]`` applied on the left."""
    x, y, z = points.T
    zero, one = np.zeros_like(x), np.ones_like(x)
    return np.stack(
        [
            np.stack([one, zero, zero, zero, z, -y], -1),
            np.stack([zero, one, zero, -z, zero, x], -1),
            np.stack([zero, zero, one, y, -x, zero], -1),
        ],
        1,
    )


def joint_alignment(
    T_a_b: np.ndarray,
    surface_b: tuple[np.ndarray, np.ndarray],
    view_a: View,
    K: np.ndarray,
    points_b: np.ndarray,
    pixels_a: np.ndarray,
    depth_sigma_m: float,
    pixel_sigma: float,
    min_surface_points: int = 100,
    iterations: int = 10,
) -> tuple[np.ndarray, int]:
    """``T_a_b`` ``(4, 4)`` refined by Gauss-Newton on two weighted terms: the reprojection error
    (px, over ``pixel_sigma``) of frame ``b``'s matched points ``(M, 3)`` at their pixels
    ``(M, 2)`` in image ``a``, and the point-to-plane distance (m, over ``depth_sigma_m``) of
    frame ``b``'s surface samples (points, normals) to image ``a``'s depth at the pixel each
    projects to (projective association on ``a``'s object mask; distances over a gate, 1 cm
    and then three robust spreads, are left out). The depth fixes what a small object's pixels
    barely show (a turn about the object against a sideways move), the matches what the
    surface leaves free (a cylinder's turn about its axis, a plane's slide). Returns the
    transform and how many surface points supported it; with fewer than
    ``min_surface_points``, the matches' fit alone."""
    surface_points, surface_normals = surface_b
    depth_a = view_a.depth.astype(np.float64)
    on_object = depth_interior(view_a)
    height, width = depth_a.shape
    inverse_K = np.linalg.inv(K)
    T = np.asarray(T_a_b, dtype=np.float64).copy()
    gate, supported = 0.01, 0
    for iteration in range(iterations):
        rotation, translation = T[:3, :3], T[:3, 3]
        hessian, gradient = np.zeros((6, 6)), np.zeros(6)
        moved = surface_points @ rotation.T + translation
        normals = surface_normals @ rotation.T
        pixels = _project(moved, K)
        columns, rows = np.floor(pixels[:, 0]).astype(int), np.floor(pixels[:, 1]).astype(int)
        inside = (columns >= 0) & (columns < width) & (rows >= 0) & (rows < height)
        columns, rows = np.clip(columns, 0, width - 1), np.clip(rows, 0, height - 1)
        depth = depth_a[rows, columns]
        seen = np.stack([columns + 0.5, rows + 0.5, np.ones_like(depth)], -1) @ inverse_K.T
        distance = ((moved - seen * depth[:, None]) * normals).sum(1)
        used = inside & (moved[:, 2] > 0) & on_object[rows, columns] & (np.abs(distance) < gate)
        supported = int(used.sum())
        if supported >= min_surface_points:
            rows_d = np.einsum("ni,nij->nj", normals[used], _point_jacobian(moved[used]))
            hessian += rows_d.T @ rows_d / depth_sigma_m**2
            gradient += rows_d.T @ distance[used] / depth_sigma_m**2
            if iteration >= 1:
                spread = 1.4826 * float(np.median(np.abs(distance[used])))
                gate = max(3 * spread, 0.002)
        matched = points_b @ rotation.T + translation
        x, y, z = matched.T
        projection = np.zeros((len(matched), 2, 3))
        projection[:, 0, 0], projection[:, 0, 2] = K[0, 0] / z, -K[0, 0] * x / z**2
        projection[:, 1, 1], projection[:, 1, 2] = K[1, 1] / z, -K[1, 1] * y / z**2
        rows_p = (projection @ _point_jacobian(matched)).reshape(-1, 6)
        error = (_project(matched, K) - pixels_a).reshape(-1)
        hessian += rows_p.T @ rows_p / pixel_sigma**2
        gradient += rows_p.T @ error / pixel_sigma**2
        step = -np.linalg.solve(hessian + 1e-9 * np.eye(6), gradient)
        T = twist_to_transform(torch.from_numpy(step)).numpy() @ T
        if np.abs(step).max() < 1e-7:
            break
    return T, supported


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
    the stage marks it ``doubtful``, so that the next stage of a chain refines from there."""

    name = "features"

    def __init__(
        self,
        K: np.ndarray,
        min_inliers: int = 8,
        min_inlier_share: float = 0.25,
        inlier_m: float = 0.005,
        ratio: float = 0.8,
        contrast_threshold: float = 0.02,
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
        self.matcher = _SiftMatcher(ratio, contrast_threshold)
        self.inliers = 0  # of the last estimate, for reports and tests
        self.reset()

    def reset(self) -> None:
        self.pixel_offset = math.inf  # median inlier offset (px at 384) between the two images
        self.settled = self.doubtful = False

    def set_intrinsics(self, K: np.ndarray) -> None:
        super().set_intrinsics(K)
        self.target_surface.clear()  # its points were back-projected with the old K

    def _surface(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        return surface_samples(view, self.K, self.surface_points)

    def relative_pose(self, current: View, target: View) -> torch.Tensor | None:
        """``T_cur_tar`` ``(4, 4)`` float64, or ``None`` without enough 3D-consistent matches."""
        pixels_current, pixels_target = self.matcher.match(current, target)
        points_current, valid_current = back_project(current, pixels_current, self.K)
        points_target, valid_target = back_project(target, pixels_target, self.K)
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
        self.settled = self.doubtful = False
        T_cur_tar = self.relative_pose(current, target)
        if T_cur_tar is None:
            return None
        small = (
            float(T_cur_tar[:3, 3].norm()) < self.doubt_m
            and math.degrees(float(rotation_angle(T_cur_tar[:3, :3]))) < self.doubt_deg
        )
        self.doubtful = small and not self.settled  # the image says the camera is not there
        return _move(current, T_cur_tar)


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
        L = point_interaction(x, y, 1.0 / image["depth"][rows])
        return -(gradient[:, :, None] * L).sum(1)

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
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
        cost = float(error @ error) / len(error)
        self.settled = cost < self.last_cost and blur <= self.blur_px
        self.mu = self.mu * 0.5 if cost < self.last_cost else self.mu * 2.0
        self.last_cost = cost
        hessian = interaction.T @ interaction
        velocity = -np.linalg.solve(
            hessian + self.mu * np.diag(np.diag(hessian)), interaction.T @ error
        )
        return _move(current, twist_to_transform(torch.from_numpy(velocity)))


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
        self.matcher = _SiftMatcher(ratio, contrast_threshold=0.04, min_object_px=0)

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
        interaction = point_interaction(x, y, np.full_like(x, 1.0 / depth)).reshape(-1, 6)
        velocity = -self.gain * np.linalg.pinv(interaction) @ error
        rotation = axis_angle_to_matrix(torch.from_numpy(velocity[3:]).double())
        step = rotation_translation_to_transform(rotation, torch.from_numpy(velocity[:3]).double())
        return _move(current, step)


class StageChain(FineStage):
    """Fine stages tried in order on each look: the first that can act, and does not doubt
    its estimate (a stage's ``doubtful``), does; a doubtful move is kept for when no later
    stage can act. ``settled`` is the acting stage's."""

    def __init__(self, *stages) -> None:
        self.stages = stages
        self.name = "+".join(stage.name for stage in stages)
        self.acting: FineStage | None = None

    def reset(self) -> None:
        for stage in self.stages:
            stage.reset()

    def set_intrinsics(self, K: np.ndarray) -> None:
        for stage in self.stages:
            stage.set_intrinsics(K)

    @property
    def settled(self) -> bool:
        return self.acting is not None and self.acting.settled

    @property
    def local(self) -> bool:
        return self.acting is not None and self.acting.local

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        fallback = self.acting = None
        for stage in self.stages:
            pose = stage.next_camera_pose(current, target)
            if pose is not None and not stage.doubtful:
                self.acting = stage
                return pose
            if pose is not None and fallback is None:
                fallback = (stage, pose)
        if fallback is None:
            return None
        self.acting, pose = fallback
        return pose


@fine_stage("features+photometric")
def features_then_photometric(K: np.ndarray) -> StageChain:
    """SIFT + depth where the object shows enough texture, photometric servoing elsewhere."""
    return StageChain(FeatureStage(K), PhotometricStage(K))

"""Servo metrics: ADD (metres), PCS_eps (share of episodes with ADD below eps), and the
success criteria of the peers: strict (ViT-VS: 1 cm and 1 deg), CNS's and ViT-VS's."""

import numpy as np
import torch
from torch import Tensor

from ..geometry import geodesic_angle, transform_invert, transform_points


def add_metric(
    T_world_cam_final: Tensor, T_world_cam_target: Tensor, points_world: Tensor
) -> Tensor:
    """ADD ``(B,)``: mean distance between the object's ``(N, 3)`` world points seen from the final
    and from the target camera, i.e. ``mean ||inv(T_final) x - inv(T_target) x||``."""
    seen_final = transform_points(transform_invert(T_world_cam_final), points_world)
    seen_target = transform_points(transform_invert(T_world_cam_target), points_world)
    return (seen_final - seen_target).norm(dim=-1).mean(-1)


def add_s_metric(
    T_world_cam_final: Tensor, T_world_cam_target: Tensor, points_world: Tensor
) -> Tensor:
    """ADD-S ``(B,)`` (the symmetric-object metric of PoseCNN's paper): the mean distance from
    each object point seen from the final camera to the nearest point seen from the target."""
    from scipy.spatial import cKDTree

    seen_final = transform_points(transform_invert(T_world_cam_final), points_world)
    seen_target = transform_points(transform_invert(T_world_cam_target), points_world)
    distances = [
        cKDTree(target.double().numpy()).query(final.double().numpy())[0].mean()
        for final, target in zip(seen_final, seen_target, strict=True)
    ]
    return torch.tensor(distances, dtype=seen_final.dtype)


def pose_errors(T_world_cam_final: Tensor, T_world_cam_target: Tensor) -> tuple[Tensor, Tensor]:
    """Rotation (rad) and translation (m) errors ``(B,)`` between final and target cameras."""
    rotation = geodesic_angle(T_world_cam_final[..., :3, :3], T_world_cam_target[..., :3, :3])
    translation = (T_world_cam_final[..., :3, 3] - T_world_cam_target[..., :3, 3]).norm(dim=-1)
    return rotation, translation


def strict_success(translation_error_m: float, rotation_error_deg: float) -> bool:
    """Strict success (ViT-VS, Felton et al.): the final camera within 1 cm and 1 deg of the
    target camera."""
    return translation_error_m < 0.01 and rotation_error_deg < 1.0


CNS_SHARE, CNS_DEG = 0.10, 10.0
VITVS_CUT = 0.10


def cns_success(
    translation_error_m: float, rotation_error_deg: float, target_distance_m: float
) -> bool:
    """CNS's success (Chen et al., its ``cns/benchmark``): the final translation error below
    10 % of the target camera's distance to the scene centre (here the object's centre) and
    the rotation error below 10 deg."""
    return translation_error_m < CNS_SHARE * target_distance_m and rotation_error_deg < CNS_DEG


def vitvs_success(
    translation_error_m: float,
    rotation_error_deg: float,
    start_translation_m: float,
    start_rotation_deg: float,
) -> bool:
    """ViT-VS's success: both errors cut by 90 % from the start (to at most a tenth of the start
    camera's translation and rotation from the target), or strict success."""
    cut = (
        translation_error_m <= VITVS_CUT * start_translation_m
        and rotation_error_deg <= VITVS_CUT * start_rotation_deg
    )
    return cut or strict_success(translation_error_m, rotation_error_deg)


def pcs(add: np.ndarray, eps: float | np.ndarray) -> np.ndarray | float:
    """PCS_eps: the share of ``add`` values strictly below each ``eps`` (failed episodes carry
    ``inf``, so they count as misses)."""
    add = np.asarray(add, dtype=np.float64)
    eps_array = np.atleast_1d(np.asarray(eps, dtype=np.float64))
    shares = (
        (add[None, :] < eps_array[:, None]).mean(axis=1) if len(add) else np.zeros(len(eps_array))
    )
    return float(shares[0]) if np.ndim(eps) == 0 else shares


MIN_SHARED_PX = 64  # fewer object pixels in both images than this: too few to tell
FLAT_GREY = 0.5  # grey levels: a spread below this is a surface without texture
AGREEMENT_SIDE_PX = 128  # the box of the shared object pixels is compared at this longer side
PRINT_BAND_PX = (1.0, 3.0)  # the difference of Gaussians (sigmas at that size) kept of each image
EDGE_PX = 2  # object pixels this near the silhouette are left out (the band-pass sees past it)
GREY_WEIGHTS = np.array([0.299, 0.587, 0.114])  # RGB -> grey level (ITU-R BT.601 luma)


def resized_like(
    rgb: np.ndarray, mask: np.ndarray, like: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``rgb`` ``(H, W, 3)`` and its bool ``mask`` ``(H, W)`` at the size of the image ``like``
    (area averaging for the image, nearest for the mask); unchanged where they match."""
    if rgb.shape == like.shape:
        return rgb, mask
    import cv2

    size = (like.shape[1], like.shape[0])
    small = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), small


def appearance_agreement(
    rgb_a: np.ndarray, mask_a: np.ndarray, rgb_b: np.ndarray, mask_b: np.ndarray
) -> float:
    """Normalised cross-correlation of two uint8 RGB images ``(H, W, 3)`` over the object
    pixels both bool masks ``(H, W)`` hold, of their grey levels band-passed at a fixed size of
    the object (``AGREEMENT_SIDE_PX``, ``PRINT_BAND_PX``): the print's strokes count, the
    shading of a changed light little. 1 where the object looks the same up to a gain and an
    offset, near 0 where another side of it is seen (a can's twin side, printed alike in the
    large, differs in its strokes); ``-inf`` where they share fewer than ``MIN_SHARED_PX``
    pixels; 1 where both are flat there (no texture to tell them apart), 0 where one alone is.
    Image ``b`` is resized to ``a``'s size where they differ."""
    import cv2

    rgb_b, mask_b = resized_like(rgb_b, mask_b, rgb_a)
    shared = mask_a & mask_b
    if shared.sum() < MIN_SHARED_PX:
        return -np.inf
    grey_a, grey_b = (rgb.astype(np.float64) @ GREY_WEIGHTS for rgb in (rgb_a, rgb_b))
    spread_a, spread_b = grey_a[shared].std(), grey_b[shared].std()
    if min(spread_a, spread_b) < FLAT_GREY:  # no texture to compare: alike if both are flat
        return 1.0 if max(spread_a, spread_b) < FLAT_GREY else 0.0
    rows, cols = np.nonzero(shared)
    box = np.s_[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    height, width = shared[box].shape
    scale = AGREEMENT_SIDE_PX / max(height, width)
    size = (max(round(width * scale), 1), max(round(height * scale), 1))
    kernel = np.ones((2 * EDGE_PX + 1,) * 2, np.uint8)
    inner = cv2.resize(shared[box].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
    inner = cv2.erode(inner, kernel) > 0
    if inner.sum() < MIN_SHARED_PX:  # a sliver: too thin to keep anything off its edge
        return -np.inf
    band = []
    for grey in (grey_a, grey_b):
        small = cv2.resize(grey[box], size, interpolation=cv2.INTER_AREA)
        fine, coarse = (cv2.GaussianBlur(small, (0, 0), sigma) for sigma in PRINT_BAND_PX)
        detail = (fine - coarse)[inner]
        band.append(detail - detail.mean())
    a, b = band
    spread = np.sqrt((a * a).mean() * (b * b).mean())
    return float((a * b).mean() / spread) if spread > 0 else 0.0

"""The joint refinement of a pose from matched points and the object's depth surface."""

import numpy as np
import torch

from ...geometry import twist_to_transform
from ...geometry.depth import depth_interior, points_to_pixels, points_to_twist_jacobian
from ...recipe import View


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
    on_object = depth_interior(view_a.depth, view_a.mask)
    height, width = depth_a.shape
    inverse_K = np.linalg.inv(K)
    T = np.asarray(T_a_b, dtype=np.float64).copy()
    gate, supported = 0.01, 0
    for iteration in range(iterations):
        rotation, translation = T[:3, :3], T[:3, 3]
        hessian, gradient = np.zeros((6, 6)), np.zeros(6)
        moved = surface_points @ rotation.T + translation
        normals = surface_normals @ rotation.T
        pixels = points_to_pixels(moved, K)
        columns, rows = np.floor(pixels[:, 0]).astype(int), np.floor(pixels[:, 1]).astype(int)
        inside = (columns >= 0) & (columns < width) & (rows >= 0) & (rows < height)
        columns, rows = np.clip(columns, 0, width - 1), np.clip(rows, 0, height - 1)
        depth = depth_a[rows, columns]
        seen = np.stack([columns + 0.5, rows + 0.5, np.ones_like(depth)], -1) @ inverse_K.T
        distance = ((moved - seen * depth[:, None]) * normals).sum(1)
        used = inside & (moved[:, 2] > 0) & on_object[rows, columns] & (np.abs(distance) < gate)
        supported = int(used.sum())
        if supported >= min_surface_points:
            rows_d = np.einsum("ni,nij->nj", normals[used], points_to_twist_jacobian(moved[used]))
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
        rows_p = (projection @ points_to_twist_jacobian(matched)).reshape(-1, 6)
        error = (points_to_pixels(matched, K) - pixels_a).reshape(-1)
        hessian += rows_p.T @ rows_p / pixel_sigma**2
        gradient += rows_p.T @ error / pixel_sigma**2
        step = -np.linalg.solve(hessian + 1e-9 * np.eye(6), gradient)
        T = twist_to_transform(torch.from_numpy(step)).numpy() @ T
        if np.abs(step).max() < 1e-7:
            break
    return T, supported

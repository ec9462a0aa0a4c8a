"""Depth images and the pinhole camera, in numpy (float64 unless said): back-projection,
surfaces and normals, projection and the point interaction matrix.

Conventions: OpenCV camera axes (x right, y down, z forward), depth in metres along the optical
axis (0: no depth), ``K`` ``(3, 3)`` intrinsics, pixel ``(u, v)`` = ``(column, row)`` with pixel
centres at ``+0.5`` (``docs/conventions.md``). A ``mask`` is ``(H, W)`` bool, the object's
pixels.
"""

import numpy as np

SMOOTH_DEPTH_M = 0.005  # four neighbouring depths this close are one surface to interpolate
OUTLINE_PX = 1  # the object's depth is trusted this far inside its mask's outline


def depth_interior(depth: np.ndarray, mask: np.ndarray, outline_px: int = OUTLINE_PX) -> np.ndarray:
    """``(H, W)`` bool: the object's pixels with depth, at least ``outline_px`` inside its mask
    (the image's border is no outline). A mask's outline mixes the object's depth with what
    lies behind it, and a predicted mask's outline may lie off the object."""
    import cv2

    on_object = mask & (depth > 0)
    if outline_px <= 0:
        return on_object
    kernel = np.ones((2 * outline_px + 1, 2 * outline_px + 1), np.uint8)
    return cv2.erode(on_object.astype(np.uint8), kernel) > 0


def pixels_to_points(
    pixels: np.ndarray, depth: np.ndarray, mask: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``(N, 3)`` of ``(N, 2)`` pixels from a depth image ``(H, W)``, and
    which of them lie on the object (``depth_interior``: inside the mask's outline, with
    depth). The depth is interpolated bilinearly between the four nearest pixel centres where
    they all lie on the object within ``SMOOTH_DEPTH_M`` of each other (a keypoint sits between
    pixels), else taken at the pixel itself."""
    height, width = depth.shape
    columns = np.clip(pixels[:, 0].astype(np.int64), 0, width - 1)
    rows = np.clip(pixels[:, 1].astype(np.int64), 0, height - 1)
    at_pixel = depth[rows, columns].astype(np.float64)
    interior = depth_interior(depth, mask)
    valid = interior[rows, columns]
    x = np.clip(pixels[:, 0] - 0.5, 0, width - 1.001)
    y = np.clip(pixels[:, 1] - 0.5, 0, height - 1.001)
    left, top = x.astype(np.int64), y.astype(np.int64)
    corners = [(top + dy, left + dx) for dy in (0, 1) for dx in (0, 1)]
    near = np.stack([depth[r, c] for r, c in corners], 1).astype(np.float64)
    on_object = np.stack([interior[r, c] for r, c in corners], 1).all(1)
    smooth = on_object & (near.max(1) - near.min(1) < SMOOTH_DEPTH_M)
    fx, fy = (x - left)[:, None], (y - top)[:, None]
    weights = np.concatenate([(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx], 1)
    at_pixel = np.where(valid & smooth, (weights * near).sum(1), at_pixel)
    rays = np.concatenate([pixels, np.ones((len(pixels), 1))], 1) @ np.linalg.inv(K).T
    return rays * at_pixel[:, None], valid


def depth_to_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` camera-frame points of a depth image ``(H, W)`` at the pixel centres."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    pixels = np.stack([u, v, np.ones_like(u)], -1)
    return (pixels @ np.linalg.inv(K).T) * depth[..., None]


def depth_to_normals(
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    smooth_px: int = 5,
    step_px: int = 2,
    max_slope: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame unit normals ``(H, W, 3)`` of the object's surface, facing the camera, and
    where they hold ``(H, W)`` bool. They come from the object's depth averaged over
    ``smooth_px`` (a noisy sensor still gives the surface's orientation), by central
    differences ``step_px`` apart; they hold where that whole neighbourhood lies on the object
    with depth and the depth changes by at most ``max_slope`` times the sideways distance
    (steeper is a depth edge, or a surface seen too obliquely to trust)."""
    import cv2

    on_object = depth_interior(depth, mask)
    window, outside = (smooth_px, smooth_px), cv2.BORDER_CONSTANT  # beyond the image: no object
    weight = cv2.blur(on_object.astype(np.float64), window, borderType=outside)
    smoothed = cv2.blur(np.where(on_object, depth, 0.0), window, borderType=outside)
    full = weight > 0.999
    points = depth_to_points(np.where(full, smoothed / np.maximum(weight, 1e-9), 0.0), K)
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


def depth_to_surface_samples(
    depth: np.ndarray, mask: np.ndarray, K: np.ndarray, count: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` points ``(N, 3)`` of the object's depth surface, camera frame, with their
    normals ``(N, 3)``, drawn evenly at random (seeded) from where the normals hold."""
    normals, valid = depth_to_normals(depth, mask, K)
    rows, columns = np.nonzero(valid)
    if len(rows) > count:
        keep = np.random.default_rng(seed).choice(len(rows), count, replace=False)
        rows, columns = rows[keep], columns[keep]
    points = depth_to_points(depth.astype(np.float64), K)
    return points[rows, columns], normals[rows, columns]


def points_to_pixels(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(N, 2)`` pixels of ``(N, 3)`` camera-frame points (in front of the camera)."""
    return points[:, :2] / points[:, 2:3] @ K[:2, :2].T + K[:2, 2]


def points_to_twist_jacobian(points: np.ndarray) -> np.ndarray:
    """``(N, 3, 6)``: how points ``(N, 3)`` move under a small twist ``[v, w]`` applied on the
    left (``p -> p + v + w x p``)."""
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


def points_to_interaction(x: np.ndarray, y: np.ndarray, inverse_depth: np.ndarray) -> np.ndarray:
    """``(N, 2, 6)`` interaction matrices of image points at normalised coordinates ``(N,)``
    and inverse depths ``(N,)``: ``d(x, y)/dt = L [v, w]`` for the camera's twist in its own
    frame (Chaumette and Hutchinson 2006)."""
    zero = np.zeros_like(x)
    rows_x = np.stack([-inverse_depth, zero, x * inverse_depth, x * y, -(1 + x * x), y], -1)
    rows_y = np.stack([zero, -inverse_depth, y * inverse_depth, 1 + y * y, -x * y, -x], -1)
    return np.stack([rows_x, rows_y], 1)


def depth_to_plane(
    depth: np.ndarray,
    pixels: np.ndarray,
    tolerance_m: float,
    trials: int = 128,
    samples: int = 2000,
    min_share: float = 0.3,
    seed: int = 0,
) -> np.ndarray | None:
    """The plane on which most of the depth at ``pixels`` ``(H, W)`` bool lies, or ``None``
    where under 50 of them have depth or no plane holds ``min_share`` of them: RANSAC over
    ``trials`` triples among ``samples`` of those pixels with depth (drawn with replacement;
    all where fewer), then least squares over the best triple's inliers, the pixels whose
    depth is within ``tolerance_m`` of the plane's.

    A plane not through the camera centre has an inverse depth affine in the pixel, so no
    ``K`` is needed: the plane is ``(3,)`` float64 ``(a, b, c)`` with ``1 / z = a u + b v + c``
    (``plane_depth``)."""
    rows, columns = np.nonzero(pixels & (depth > 0))
    if len(rows) < 50:
        return None
    rng = np.random.default_rng(seed)
    if len(rows) > samples:
        chosen = rng.integers(0, len(rows), samples)
        rows, columns = rows[chosen], columns[chosen]
    z = depth[rows, columns].astype(np.float64)
    A = np.stack([columns + 0.5, rows + 0.5, np.ones(len(rows))], 1)
    triples = rng.integers(0, len(rows), (trials, 3))
    A_triples = A[triples]
    solvable = np.abs(np.linalg.det(A_triples)) > 1e-9
    if not solvable.any():
        return None
    planes = np.linalg.solve(A_triples[solvable], (1 / z[triples[solvable]])[..., None])[..., 0]
    inliers = np.abs(_inverse_to_depth(A @ planes.T) - z[:, None]) < tolerance_m
    best = int(inliers.sum(0).argmax())
    if inliers[:, best].sum() < min_share * len(rows):
        return None
    kept = inliers[:, best]
    return np.linalg.lstsq(A[kept], 1 / z[kept], rcond=None)[0]


def plane_depth(plane: np.ndarray, rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """The depth (m) of ``depth_to_plane``'s ``plane`` at the pixels ``(rows, columns)``: inf
    where the plane does not lie in front of the camera."""
    inverse = plane[0] * (columns + 0.5) + plane[1] * (rows + 0.5) + plane[2]
    return _inverse_to_depth(inverse)


def _inverse_to_depth(inverse: np.ndarray) -> np.ndarray:
    return np.where(inverse > 0, 1 / np.maximum(inverse, 1e-12), np.inf)

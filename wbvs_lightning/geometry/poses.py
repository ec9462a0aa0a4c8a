"""Rigid transforms as batched ``(..., 4, 4)`` torch tensors.

``T_a_b`` maps points in frame ``b`` into frame ``a``. The 7-vector ``p`` encoding a transform is
``[tx, ty, tz, qw, qx, qy, qz]`` with a canonical unit quaternion (``w >= 0``).
"""

import torch
from torch import Tensor

from .rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_nearest_rotation,
    matrix_to_quaternion,
    quaternion_to_matrix,
)


def rotation_translation_to_transform(rotation: Tensor, translation: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotations and ``(..., 3)`` translations to ``(..., 4, 4)`` transforms."""
    batch = rotation.shape[:-2]
    transform = torch.zeros(batch + (4, 4), dtype=rotation.dtype, device=rotation.device)
    transform[..., :3, :3] = rotation
    transform[..., :3, 3] = translation
    transform[..., 3, 3] = 1
    return transform


def transform_invert(transform: Tensor) -> Tensor:
    """Inverse ``T_b_a`` of ``(..., 4, 4)`` rigid transforms ``T_a_b``, without a matrix inverse."""
    rotation_t = transform[..., :3, :3].transpose(-1, -2)
    translation = -(rotation_t @ transform[..., :3, 3:]).squeeze(-1)
    return rotation_translation_to_transform(rotation_t, translation)


def transform_compose(transform_a_b: Tensor, transform_b_c: Tensor) -> Tensor:
    """``T_a_c = T_a_b @ T_b_c`` for ``(..., 4, 4)`` batches (broadcasting)."""
    return transform_a_b @ transform_b_c


def poses_to_relative(transform_world_src: Tensor, transform_world_tar: Tensor) -> Tensor:
    """Relative transform ``T_src_tar = inv(T_world_src) @ T_world_tar``, ``(..., 4, 4)``.

    It satisfies ``T_world_src @ T_src_tar == T_world_tar``.
    """
    return transform_invert(transform_world_src) @ transform_world_tar


def transform_to_pose7(transform: Tensor) -> Tensor:
    """``(..., 4, 4)`` transforms to ``(..., 7)`` vectors ``[tx, ty, tz, qw, qx, qy, qz]``."""
    return torch.cat([transform[..., :3, 3], matrix_to_quaternion(transform[..., :3, :3])], -1)


def pose7_to_transform(pose7: Tensor) -> Tensor:
    """``(..., 7)`` vectors ``[t, q(w, x, y, z)]`` to ``(..., 4, 4)``; ``q`` is normalised here."""
    return rotation_translation_to_transform(quaternion_to_matrix(pose7[..., 3:]), pose7[..., :3])


def transform_points(transform: Tensor, points: Tensor) -> Tensor:
    """Apply ``(..., 4, 4)`` transforms to ``(..., N, 3)`` points; returns ``(..., N, 3)``."""
    return points @ transform[..., :3, :3].transpose(-1, -2) + transform[..., None, :3, 3]


def _skew(vector: Tensor) -> Tensor:
    """``(..., 3)`` vectors to ``(..., 3, 3)`` cross-product matrices ``[v]_x``."""
    x, y, z = vector.unbind(-1)
    zero = torch.zeros_like(x)
    rows = [torch.stack(r, -1) for r in ((zero, -z, y), (z, zero, -x), (-y, x, zero))]
    return torch.stack(rows, -2)


def _left_jacobian_terms(angle: Tensor) -> tuple[Tensor, Tensor]:
    """``a = (1 - cos t) / t^2`` and ``b = (t - sin t) / t^3`` with their limits at ``t -> 0``."""
    small = angle < 1e-4
    safe = torch.where(small, torch.ones_like(angle), angle)
    a = torch.where(small, 0.5 - angle**2 / 24, (1 - torch.cos(safe)) / safe**2)
    b = torch.where(small, 1 / 6 - angle**2 / 120, (safe - torch.sin(safe)) / safe**3)
    return a, b


def twist_to_transform(twist: Tensor) -> Tensor:
    """SE(3) exponential: ``(..., 6)`` twists ``[v, w]`` (translation part first, ``w`` a
    rotation vector in radians) to ``(..., 4, 4)`` transforms."""
    v, w = twist[..., :3], twist[..., 3:]
    a, b = _left_jacobian_terms(w.norm(dim=-1))
    skew = _skew(w)
    eye = torch.eye(3, dtype=twist.dtype, device=twist.device)
    V = eye + a[..., None, None] * skew + b[..., None, None] * skew @ skew
    return rotation_translation_to_transform(axis_angle_to_matrix(w), (V @ v[..., None])[..., 0])


def transform_to_twist(transform: Tensor) -> Tensor:
    """SE(3) logarithm, the inverse of ``twist_to_transform`` for rotation angles below pi:
    ``(..., 4, 4)`` to ``(..., 6)`` twists ``[v, w]``."""
    w = matrix_to_axis_angle(transform[..., :3, :3])
    a, b = _left_jacobian_terms(w.norm(dim=-1))
    skew = _skew(w)
    eye = torch.eye(3, dtype=transform.dtype, device=transform.device)
    V = eye + a[..., None, None] * skew + b[..., None, None] * skew @ skew
    v = torch.linalg.solve(V, transform[..., :3, 3:])[..., 0]
    return torch.cat([v, w], -1)


def transform_interpolate(transform_a: Tensor, transform_b: Tensor, fraction: Tensor) -> Tensor:
    """Poses ``(..., 4, 4)`` a ``fraction`` ``(...)`` of the way from ``T_world_a`` to
    ``T_world_b`` along the screw motion ``T_a exp(fraction log(T_a^-1 T_b))`` (0 gives ``a``,
    1 gives ``b``; a rotation about a point is followed as an arc around that point)."""
    twist = transform_to_twist(poses_to_relative(transform_a, transform_b))
    return transform_a @ twist_to_transform(twist * fraction[..., None])


def transform_interpolate_geodesic(
    transform_a: Tensor, transform_b: Tensor, fraction: Tensor
) -> Tensor:
    """Poses ``(..., 4, 4)`` a ``fraction`` ``(...)`` of the way from ``T_world_a`` to
    ``T_world_b`` along the geodesic of SE(3) with the product metric of SO(3) and R^3: the
    rotation ``R_a exp(fraction log(R_a^T R_b))`` and the position on the straight line between
    the two (0 gives ``a``, 1 gives ``b``). Unlike the screw motion it never swings wide of
    both ends."""
    relative = transform_a[..., :3, :3].transpose(-1, -2) @ transform_b[..., :3, :3]
    turn = axis_angle_to_matrix(matrix_to_axis_angle(relative) * fraction[..., None])
    rotation = transform_a[..., :3, :3] @ turn
    f = fraction[..., None]
    translation = (1 - f) * transform_a[..., :3, 3] + f * transform_b[..., :3, 3]
    return rotation_translation_to_transform(rotation, translation)


def transform_to_bounded(transform: Tensor, max_translation: float, max_angle: float) -> Tensor:
    """The share of a move ``T_a_b`` ``(..., 4, 4)`` (from frame ``a``) that turns by at most
    ``max_angle`` (rad) and translates by at most ``max_translation``: the move itself where it
    is within both, else the largest fraction of its screw motion within both (the arc about
    the point it turns about), or of its geodesic where that arc's chord would be longer."""
    twist = transform_to_twist(transform)
    angle = twist[..., 3:].norm(dim=-1)
    length = transform[..., :3, 3].norm(dim=-1)
    fraction = torch.ones_like(angle)
    fraction = torch.minimum(fraction, max_angle / angle.clamp_min(1e-12))
    fraction = torch.minimum(fraction, max_translation / length.clamp_min(1e-12))
    screw = twist_to_transform(twist * fraction[..., None])
    identity = torch.eye(4, dtype=transform.dtype, device=transform.device).expand_as(transform)
    geodesic = transform_interpolate_geodesic(identity, transform, fraction)
    within = screw[..., :3, 3].norm(dim=-1) <= max_translation
    bounded = torch.where(within[..., None, None], screw, geodesic)
    return torch.where((fraction >= 1)[..., None, None], transform, bounded)


def points_to_rigid_transform(points_a: Tensor, points_b: Tensor) -> Tensor:
    """Least-squares rigid ``T_a_b`` ``(..., 4, 4)`` with ``points_a ~ T_a_b points_b`` for
    matched ``(..., N, 3)`` point sets (Kabsch: SVD of the centred cross-covariance, with the
    determinant fixed to +1); needs ``N >= 3`` points not on one line."""
    mean_a, mean_b = points_a.mean(-2, keepdim=True), points_b.mean(-2, keepdim=True)
    covariance = (points_b - mean_b).transpose(-1, -2) @ (points_a - mean_a)
    rotation = matrix_to_nearest_rotation(covariance).transpose(-1, -2)
    translation = mean_a[..., 0, :] - (rotation @ mean_b[..., 0, :, None])[..., 0]
    return rotation_translation_to_transform(rotation, translation)


def transforms_to_mean(transforms: Tensor) -> Tensor:
    """The mean ``(..., 4, 4)`` of ``(..., N, 4, 4)`` rigid transforms: the rotation nearest the
    sum of the rotations (chordal L2 mean: SVD, determinant fixed to +1) and the mean
    translation."""
    rotation = matrix_to_nearest_rotation(transforms[..., :3, :3].sum(-3))
    return rotation_translation_to_transform(rotation, transforms[..., :3, 3].mean(-2))

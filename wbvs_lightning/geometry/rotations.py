"""Rotations as batched torch tensors.

Conventions: quaternions are ``(..., 4)`` in ``(w, x, y, z)`` order, unit norm, canonical sign
``w >= 0`` (for ``w = 0``, the first non-zero of ``x, y, z`` is positive); rotation matrices are
``(..., 3, 3)`` and act on column vectors; angles in radians.
"""

import torch
from torch import Tensor


def quaternion_canonical(q: Tensor) -> Tensor:
    """Normalise ``(..., 4)`` quaternions and pick the sign of ``q`` or ``-q`` whose first
    non-zero component (in ``w, x, y, z`` order) is positive."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    leading = (q.abs() > 1e-7).int().argmax(dim=-1, keepdim=True)
    q = torch.where(torch.gather(q, -1, leading) < 0, -q, q)
    # a |w| below the threshold may still carry a stray minus sign; w >= 0 must hold exactly
    return torch.cat([q[..., :1].abs(), q[..., 1:]], dim=-1)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """``(..., 4)`` quaternions ``(w, x, y, z)`` (normalised here) to ``(..., 3, 3)`` rotations."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(rotation: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotation matrices to canonical ``(..., 4)`` quaternions ``(w, x, y, z)``.

    Uses the numerically stable branch (largest of w, x, y, z) for every element.
    """
    m = rotation
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 * component^2 for each of w, x, y, z
    squares = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    roots = squares.clamp_min(1e-12).sqrt()  # 2 * |component|
    d21, d02, d10 = (
        m[..., 2, 1] - m[..., 1, 2],
        m[..., 0, 2] - m[..., 2, 0],
        m[..., 1, 0] - m[..., 0, 1],
    )
    s01, s02, s12 = (
        m[..., 0, 1] + m[..., 1, 0],
        m[..., 0, 2] + m[..., 2, 0],
        m[..., 1, 2] + m[..., 2, 1],
    )
    candidates = torch.stack(
        [
            torch.stack([roots[..., 0] ** 2, d21, d02, d10], -1) / (2 * roots[..., 0:1]),
            torch.stack([d21, roots[..., 1] ** 2, s01, s02], -1) / (2 * roots[..., 1:2]),
            torch.stack([d02, s01, roots[..., 2] ** 2, s12], -1) / (2 * roots[..., 2:3]),
            torch.stack([d10, s02, s12, roots[..., 3] ** 2], -1) / (2 * roots[..., 3:4]),
        ],
        dim=-2,
    )
    best = squares.argmax(dim=-1)
    q = torch.gather(candidates, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    return quaternion_canonical(q)


def axis_angle_to_matrix(axis_angle: Tensor) -> Tensor:
    """``(..., 3)`` rotation vectors (axis * angle) to ``(..., 3, 3)`` rotations (Rodrigues)."""
    angle = axis_angle.norm(dim=-1, keepdim=True)
    half = 0.5 * angle
    # sin(half)/angle with its limit 1/2 at angle -> 0
    scale = torch.where(angle > 1e-8, torch.sin(half) / angle.clamp_min(1e-8), 0.5 - angle**2 / 48)
    q = torch.cat([torch.cos(half), axis_angle * scale], dim=-1)
    return quaternion_to_matrix(q)


def matrix_to_axis_angle(rotation: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotations to ``(..., 3)`` rotation vectors with angle in ``[0, pi]``."""
    q = matrix_to_quaternion(rotation)
    vector = q[..., 1:]
    sin_half = vector.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(sin_half, q[..., :1])
    scale = torch.where(sin_half > 1e-8, angle / sin_half.clamp_min(1e-8), 2.0 + 0 * angle)
    return vector * scale


def rotation_6d_to_matrix(six: Tensor) -> Tensor:
    """``(..., 6)`` vectors (two 3-D columns, Zhou et al. 2019's continuous representation) to
    ``(..., 3, 3)`` rotations by Gram-Schmidt: the first column is the first vector normalised,
    the second the second vector made orthogonal to it, the third their cross product."""
    a, b = six[..., :3], six[..., 3:]
    x = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return torch.stack([x, y, torch.linalg.cross(x, y)], dim=-1)


def matrix_to_rotation_6d(rotation: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotations to ``(..., 6)``: their first two columns (inverse of
    ``rotation_6d_to_matrix``)."""
    return torch.cat([rotation[..., :, 0], rotation[..., :, 1]], dim=-1)


def matrix_to_nearest_rotation(matrix: Tensor) -> Tensor:
    """The rotation ``(..., 3, 3)`` nearest ``(..., 3, 3)`` matrices in the Frobenius norm:
    ``U diag(1, 1, det(U V^T)) V^T`` of their SVD ``U S V^T`` (Kabsch, orthogonal Procrustes,
    the chordal mean of a sum of rotations)."""
    u, _, vh = torch.linalg.svd(matrix)
    fix = torch.ones_like(u[..., 0])
    fix[..., 2] = torch.sign(torch.linalg.det(u @ vh))
    return u @ torch.diag_embed(fix) @ vh


def rotation_angle(rotation: Tensor) -> Tensor:
    """Geodesic angle ``(...)`` in ``[0, pi]`` of ``(..., 3, 3)`` rotations from the identity."""
    q = matrix_to_quaternion(rotation)
    return 2 * torch.atan2(q[..., 1:].norm(dim=-1), q[..., 0].abs())


def geodesic_angle(rotation_a: Tensor, rotation_b: Tensor) -> Tensor:
    """Geodesic distance ``(...)`` in radians between ``(..., 3, 3)`` rotation batches."""
    return rotation_angle(rotation_a.transpose(-1, -2) @ rotation_b)


def quaternion_angle(q_a: Tensor, q_b: Tensor) -> Tensor:
    """Geodesic angle ``(...)`` between two ``(..., 4)`` quaternion batches (sign-invariant)."""
    q_a = q_a / q_a.norm(dim=-1, keepdim=True)
    q_b = q_b / q_b.norm(dim=-1, keepdim=True)
    dot = (q_a * q_b).sum(-1).abs().clamp(max=1.0)
    return 2 * torch.acos(dot)


def random_rotation(n: int, generator: torch.Generator | None = None) -> Tensor:
    """``(n, 3, 3)`` rotations uniform (Haar) on SO(3), from normalised Gaussian quaternions."""
    q = torch.randn(n, 4, generator=generator)
    return quaternion_to_matrix(q)

"""Rigid transforms as batched ``(..., 4, 4)`` torch tensors.

``T_a_b`` maps points in frame ``b`` into frame ``a``. The 7-vector ``p`` encoding a transform is
``[tx, ty, tz, qw, qx, qy, qz]`` with a canonical unit quaternion (``w >= 0``).
"""

import torch
from torch import Tensor

from .rotations import matrix_to_quaternion, quaternion_to_matrix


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

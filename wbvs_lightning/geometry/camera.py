"""Pinhole cameras in the OpenCV convention: x right, y down, z forward (optical axis).

Intrinsics ``K`` are ``(..., 3, 3)``. Pixel coordinates are continuous with the image's top-left
corner at ``(0, 0)``: the pixel in column ``u``, row ``v`` has its centre at ``(u + 0.5, v + 0.5)``
(the OpenGL/SAPIEN rasteriser's and ``grid_sample(align_corners=False)``'s convention), so the
principal point of a ``W x H`` image is ``(W / 2, H / 2)``.
"""

import math

import torch
from torch import Tensor

from .poses import rotation_translation_to_transform


def intrinsics_from_fov(fov_y: float, width: int, height: int) -> Tensor:
    """``(3, 3)`` intrinsics for a vertical field of view ``fov_y`` (radians) and square pixels."""
    if not 0.0 < fov_y < math.pi:
        raise ValueError(f"fov_y={fov_y!r} rad must lie in (0, pi); pass radians, not degrees")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size {width}x{height} must be positive")
    focal = 0.5 * height / math.tan(0.5 * fov_y)
    return torch.tensor(
        [[focal, 0.0, 0.5 * width], [0.0, focal, 0.5 * height], [0.0, 0.0, 1.0]],
        dtype=torch.float32,
    )


def look_at_to_pose(eye: Tensor, target: Tensor, roll: Tensor | None = None) -> Tensor:
    """Camera poses ``T_world_cam`` ``(B, 4, 4)`` looking from ``eye`` ``(B, 3)`` at ``target``.

    The world is z-up. At ``roll = 0`` the image's up direction (-y) is the world's up projected
    onto the image plane; ``roll`` ``(B,)`` then rotates the camera about its optical axis
    (positive: the camera turns clockwise about +z, so the scene turns counter-clockwise in the
    image). A camera looking straight down uses world +x as its reference instead of up.
    """
    forward = target - eye
    forward = forward / forward.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    world_up = torch.tensor([0.0, 0.0, 1.0], dtype=eye.dtype, device=eye.device).expand_as(forward)
    world_x = torch.tensor([1.0, 0.0, 0.0], dtype=eye.dtype, device=eye.device).expand_as(forward)
    vertical = (forward * world_up).sum(-1, keepdim=True).abs() > 1 - 1e-6
    reference = torch.where(vertical, world_x, world_up)
    right = torch.linalg.cross(forward, reference)
    right = right / right.norm(dim=-1, keepdim=True)
    down = torch.linalg.cross(forward, right)
    rotation = torch.stack([right, down, forward], dim=-1)  # columns: camera axes in world
    if roll is not None:
        rotation = rotation @ rotation_about_z(roll)
    return rotation_translation_to_transform(rotation, eye)


def rotation_about_z(angle: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotations by ``angle`` ``(...)`` radians about the z axis."""
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(angle.shape + (3, 3))


def camera_points_to_pixels(K: Tensor, points_cam: Tensor) -> Tensor:
    """Project ``(..., N, 3)`` camera-frame points with ``(..., 3, 3)`` ``K`` to ``(..., N, 2)``."""
    homogeneous = points_cam @ K.transpose(-1, -2)
    return homogeneous[..., :2] / homogeneous[..., 2:3]


def pixels_to_rays(K: Tensor, pixels: Tensor) -> Tensor:
    """Unit camera-frame rays ``(..., N, 3)`` through ``(..., N, 2)`` pixels."""
    ones = torch.ones_like(pixels[..., :1])
    rays = torch.cat([pixels, ones], -1) @ torch.linalg.inv(K).transpose(-1, -2)
    return rays / rays.norm(dim=-1, keepdim=True)

"""Object centering: a virtual rotation and zoom of the camera that puts the object's centre on
the principal point at a fixed image size (the paper's Sec. "Dimensional Reduction by Object
Centering").

The paper writes the warp as ``h = K^-1 S R K``; as a map of pixel coordinates (source pixel to
centred pixel, both in the OpenCV camera convention of ``camera.py``) it is
``H = K S R K^-1`` with ``S = diag(s, s, 1)`` and ``R = R_virtual_camera``, the rotation that takes
the ray through the object's mask centroid onto the optical axis. ``S`` scales about the principal
point, which approximates a change of depth ``dz = (1/s - 1) z`` under weak perspective.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn.utils.rnn import pad_sequence

from .poses import rotation_translation_to_transform
from .rotations import axis_angle_to_matrix, quaternion_to_matrix


def rays_to_centering_rotation(rays: Tensor) -> Tensor:
    """``(B, 3, 3)`` minimal rotations ``R`` with ``R @ ray = [0, 0, 1]`` for unit ``(B, 3)`` rays.

    The roll about the new optical axis is free in the paper; the shortest arc fixes it.
    """
    optical_axis = torch.zeros_like(rays)
    optical_axis[..., 2] = 1
    axis = torch.linalg.cross(rays, optical_axis)
    sin = axis.norm(dim=-1, keepdim=True)
    cos = (rays * optical_axis).sum(-1, keepdim=True)
    angle = torch.atan2(sin, cos)
    return axis_angle_to_matrix(axis / sin.clamp_min(1e-12) * angle)


def centering_to_homography(
    K: Tensor, rotation: Tensor, scale: Tensor, K_out: Tensor | None = None
) -> Tensor:
    """Pixel homography ``H = K_out diag(s, s, 1) R K^-1``, ``(B, 3, 3)``, source to centred
    image; the centred image has the intrinsics ``K_out`` (default ``K``)."""
    S = torch.diag_embed(torch.stack([scale, scale, torch.ones_like(scale)], -1))
    return (K if K_out is None else K_out) @ S @ rotation @ torch.linalg.inv(K)


def homography_apply(H: Tensor, pixels: Tensor) -> Tensor:
    """Map ``(B, N, 2)`` pixels through ``(B, 3, 3)`` homographies."""
    homogeneous = torch.cat([pixels, torch.ones_like(pixels[..., :1])], -1) @ H.transpose(-1, -2)
    return homogeneous[..., :2] / homogeneous[..., 2:3]


def _pixel_centres(height: int, width: int, device: torch.device) -> Tensor:
    v, u = torch.meshgrid(
        torch.arange(height, device=device), torch.arange(width, device=device), indexing="ij"
    )
    return torch.stack([u, v], -1).reshape(-1, 2).float() + 0.5


def _unit_rays(K_inv: Tensor, pixels: Tensor) -> Tensor:
    """Unit rays ``(B, 3)`` through pixels ``(B, 2)`` of cameras ``K^-1`` ``(B, 3, 3)``."""
    rays = K_inv[..., :2] @ pixels[..., None] + K_inv[..., 2:]
    return rays[..., 0] / rays[..., 0].norm(dim=-1, keepdim=True)


@dataclass
class Centering:
    """Result of ``masks_to_centering``: all tensors are batched over the first dimension."""

    rotation: Tensor  # (B, 3, 3) R_virtual_camera
    scale: Tensor  # (B,) zoom s
    homography: Tensor  # (B, 3, 3) source pixel -> centred pixel
    centroid: Tensor  # (B, 2) mask centroid in the source image, pixels
    size: Tensor  # (B,) sqrt of the mask area in the source image, pixels


def masks_to_centering(
    masks: Tensor, K: Tensor, target_size: float | Tensor, iterations: int = 3
) -> Centering:
    """Centre the objects of ``(B, H, W)`` bool masks: no 3D information is used.

    ``R`` starts from the ray through the mask centroid; because a rotation moves a region's
    centroid differently from its points, ``R`` is then refined ``iterations`` times on the
    area-weighted centroid of the warped mask. ``s`` makes the warped mask's ``sqrt(area)``
    equal to ``target_size`` pixels (a number or ``(B,)``). ``K`` is ``(3, 3)`` or ``(B, 3, 3)``.
    """
    batch, height, width = masks.shape
    if bool((torch.as_tensor(target_size) <= 0).any()):
        raise ValueError(f"target_size={target_size!r} px must be positive")
    counts = masks.reshape(batch, -1).sum(-1).float()
    if bool((counts == 0).any()):
        empty = torch.nonzero(counts == 0).flatten().tolist()
        raise ValueError(f"cannot centre empty masks (batch items {empty}): the object is not seen")
    K = K.expand(batch, 3, 3).to(masks.device, torch.float32)
    K_inv = torch.linalg.inv(K)
    # the mask's pixel centres, padded to a common count with zero weight
    grid = _pixel_centres(height, width, masks.device)
    pixels = pad_sequence([grid[m.flatten()] for m in masks], batch_first=True)
    weights = pad_sequence(
        [torch.ones(int(c), device=masks.device) for c in counts], batch_first=True
    )
    u, v = pixels[..., 0], pixels[..., 1]
    centroid = (weights[..., None] * pixels).sum(1) / counts[:, None]
    rotation = rays_to_centering_rotation(_unit_rays(K_inv, centroid))
    for step in range(iterations + 1):
        H = K @ rotation @ K_inv  # the centering homography without the zoom
        w = H[:, 2, 0, None] * u + H[:, 2, 1, None] * v + H[:, 2, 2, None]
        # local area change of a homography: det(H) / w^3, and det(H) = det(R) = 1
        area_weights = weights / w.abs() ** 3
        if step == iterations:
            break
        x = (H[:, 0, 0, None] * u + H[:, 0, 1, None] * v + H[:, 0, 2, None]) / w
        y = (H[:, 1, 0, None] * u + H[:, 1, 1, None] * v + H[:, 1, 2, None]) / w
        moments = torch.stack([(area_weights * x).sum(1), (area_weights * y).sum(1)], -1)
        warped_centroid = moments / area_weights.sum(1, keepdim=True)
        correction = rays_to_centering_rotation(_unit_rays(K_inv, warped_centroid))
        rotation = correction @ rotation
    scale = target_size / area_weights.sum(1).sqrt()
    return Centering(
        rotation=rotation,
        scale=scale,
        homography=centering_to_homography(K, rotation, scale),
        centroid=centroid,
        size=counts.sqrt(),
    )


def warp_images(
    images: Tensor,
    homography: Tensor,
    mode: str = "bilinear",
    size: tuple[int, int] | None = None,
) -> Tensor:
    """Warp ``(B, C, H, W)`` images by pixel homographies ``(B, 3, 3)`` (source to output) into
    ``(B, C, h, w)`` images, ``size = (h, w)`` (default ``(H, W)``).

    Each output pixel samples the source at ``H^-1`` of its centre; outside the source is 0.
    Use ``mode="nearest"`` for masks.
    """
    height, width = images.shape[-2:]
    grid = homography_to_grid(homography.to(images.device), (height, width), size)
    return F.grid_sample(images, grid.to(images.dtype), mode=mode, align_corners=False)


def homography_to_grid(
    homography: Tensor, in_size: tuple[int, int], out_size: tuple[int, int] | None = None
) -> Tensor:
    """``F.grid_sample``'s grid ``(B, h, w, 2)`` (``align_corners=False``) that warps images of
    ``in_size = (H, W)`` by pixel homographies ``(B, 3, 3)`` (source to output) into
    ``out_size = (h, w)`` (default ``in_size``): each output pixel centre's source position
    ``H^-1 [u, v, 1]``, normalised to ``[-1, 1]`` over the source image."""
    (height, width), (out_height, out_width) = in_size, out_size or in_size
    inverse = torch.linalg.inv(homography)[:, :, :, None, None]  # (B, 3, 3, 1, 1)
    device = homography.device
    u = torch.arange(out_width, device=device, dtype=inverse.dtype) + 0.5
    v = (torch.arange(out_height, device=device, dtype=inverse.dtype) + 0.5)[:, None]
    x, y, w = (
        inverse[:, row, 0] * u + (inverse[:, row, 1] * v + inverse[:, row, 2]) for row in range(3)
    )
    return torch.stack([2 * x / (w * width) - 1, 2 * y / (w * height) - 1], -1)


def centred_camera_pose(transform_world_cam: Tensor, rotation: Tensor) -> Tensor:
    """Pose ``T_world_virtual`` ``(B, 4, 4)`` of the virtual centred camera (same centre)."""
    zero = torch.zeros(rotation.shape[:-2] + (3,), dtype=rotation.dtype, device=rotation.device)
    return transform_world_cam @ rotation_translation_to_transform(rotation.transpose(-1, -2), zero)


def centred_pose_to_transform(
    pose7: Tensor,
    rotation_src: Tensor,
    rotation_tar: Tensor,
    scale_src: Tensor,
    scale_tar: Tensor,
    distance_src: Tensor,
) -> Tensor:
    """``T_src_tar`` ``(B, 4, 4)`` of two real cameras from the 7-vector ``p`` ``(B, 7)``
    (translation, then quaternion ``w, x, y, z``) of ``R_vsrc_vtar`` between their centred
    virtual cameras.

    ``rotation_*`` ``(B, 3, 3)`` are the centering rotations ``R_virtual_camera`` and ``scale_*``
    ``(B,)`` the zooms of ``masks_to_centering``; ``distance_src`` ``(B,)`` is the source
    camera's distance to the object's centre, which lies on the source virtual camera's axis.
    The target virtual camera looks at the same centre from ``distance_src * s_tar / s_src``
    (a larger zoom means a smaller, farther object).
    """
    R_src_vsrc = rotation_src.transpose(-1, -2)
    R_src_vtar = R_src_vsrc @ quaternion_to_matrix(pose7[:, 3:])
    centre = R_src_vsrc[..., 2] * distance_src[:, None]
    distance_tar = distance_src * scale_tar / scale_src
    position = centre - R_src_vtar[..., 2] * distance_tar[:, None]
    return rotation_translation_to_transform(R_src_vtar @ rotation_tar, position)

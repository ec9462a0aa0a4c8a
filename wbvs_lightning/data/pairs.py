"""Turning two views of an object into a training pair ``(I_src, I_tar, p)``."""

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..geometry import (
    centred_camera_pose,
    geodesic_angle,
    masks_to_centering,
    poses_to_relative,
    rotation_angle,
    transform_to_pose7,
    warp_images,
)
from ..sim.scene import RenderConfig, View


@dataclass(frozen=True)
class PairConfig:
    """How a pair is presented to the model.

    ``centering`` warps both views so the object is centred at ``object_size`` (sqrt of the mask
    area as a fraction of the image side) and reduces ``p`` to the rotation between the two
    virtual cameras; without it ``p`` is the full relative pose of the real cameras.
    ``mask_background`` blacks out everything but the object (the paper feeds segmented images).
    Pairs are drawn with a relative camera rotation in ``[min_angle_deg, max_angle_deg]``.
    """

    centering: bool = True
    object_size: float = 0.5
    mask_background: bool = False
    min_angle_deg: float = 0.0
    max_angle_deg: float = 180.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.object_size <= 1.0:
            raise ValueError(f"object_size={self.object_size!r} must be a fraction in [0.05, 1]")
        if not 0.0 <= self.min_angle_deg < self.max_angle_deg <= 180.0:
            raise ValueError(
                f"min_angle_deg={self.min_angle_deg!r}, max_angle_deg={self.max_angle_deg!r}: "
                "need 0 <= min < max <= 180"
            )

    def accepts_angle(self, angle_rad: np.ndarray | float) -> np.ndarray | bool:
        degrees = np.degrees(angle_rad)
        return (degrees >= self.min_angle_deg) & (degrees <= self.max_angle_deg)


def camera_angles(T_world_src: np.ndarray, T_world_candidates: np.ndarray) -> np.ndarray:
    """Relative rotation angles (rad) between one ``(4, 4)`` pose and ``(N, 4, 4)`` poses."""
    src = torch.tensor(np.array(T_world_src[:3, :3]), dtype=torch.float32)
    candidates = torch.tensor(np.array(T_world_candidates[:, :3, :3]), dtype=torch.float32)
    return geodesic_angle(src.expand_as(candidates), candidates).numpy()


def views_to_pair(
    view_src: View, view_tar: View, object_index: int, render: RenderConfig, config: PairConfig
) -> dict[str, Tensor]:
    """A training sample from two views; keys:

    ``image_src``, ``image_tar`` float ``(3, H, W)`` in [0, 1] (centred when centering);
    ``pose`` ``(7,)`` the 7-vector ``p`` of ``T_src_tar`` between the frames of the two images;
    ``angle`` its rotation angle (rad); ``object_index``; ``T_world_cam_src/tar`` the real cameras;
    ``T_world_view_src/tar`` the image frames (virtual cameras when centred); ``mask_src/tar``
    the masks of the fed images; ``scale_src/tar`` the centering zoom (1 without centering) and
    ``centering_src/tar`` its rotation ``R_virtual_camera`` (found from the mask alone); ``K``
    the intrinsics of the fed images. Centering works on the ``render_size`` views; the result is
    then area-averaged down to ``image_size``.
    """
    rgb = np.stack([view_src.rgb, view_tar.rgb])
    images = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255
    masks = torch.from_numpy(np.stack([view_src.mask, view_tar.mask]))
    T_world_cam = torch.from_numpy(np.stack([view_src.T_world_cam, view_tar.T_world_cam]))
    if config.centering:
        centering = masks_to_centering(masks, render.render_K, config.object_size * masks.shape[-1])
        images = warp_images(images, centering.homography)
        masks = (
            warp_images(masks[:, None].float(), centering.homography, mode="nearest")[:, 0] > 0.5
        )
        T_world_view = centred_camera_pose(T_world_cam, centering.rotation)
        scale, rotation = centering.scale, centering.rotation
    else:
        T_world_view = T_world_cam
        scale, rotation = torch.ones(2), torch.eye(3).expand(2, 3, 3)
    T_src_tar = poses_to_relative(T_world_view[0], T_world_view[1])
    if config.centering:
        T_src_tar[:3, 3] = 0  # centred views differ by a rotation about the object only
    if render.supersample > 1:
        images = F.avg_pool2d(images, render.supersample)
        masks = F.avg_pool2d(masks[:, None].float(), render.supersample)[:, 0] > 0.5
    if config.mask_background:
        images = images * masks[:, None]
    return {
        "image_src": images[0],
        "image_tar": images[1],
        "pose": transform_to_pose7(T_src_tar),
        "angle": rotation_angle(T_src_tar[:3, :3]),
        "object_index": torch.tensor(object_index),
        "T_world_cam_src": T_world_cam[0],
        "T_world_cam_tar": T_world_cam[1],
        "T_world_view_src": T_world_view[0],
        "T_world_view_tar": T_world_view[1],
        "mask_src": masks[0],
        "mask_tar": masks[1],
        "scale_src": scale[0],
        "scale_tar": scale[1],
        "centering_src": rotation[0],
        "centering_tar": rotation[1],
        "K": render.K,
    }


def pick_in_range(angles: np.ndarray, config: PairConfig, rng: np.random.Generator) -> int:
    """Index of a random candidate whose angle is in range, else of the one nearest the range."""
    inside = np.flatnonzero(config.accepts_angle(angles))
    if len(inside):
        return int(rng.choice(inside))
    low, high = math.radians(config.min_angle_deg), math.radians(config.max_angle_deg)
    return int(np.argmin(np.maximum(low - angles, angles - high)))

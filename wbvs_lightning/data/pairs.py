"""Turning two views of an object into a training pair ``(I_src, I_tar, p)``."""

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..geometry import (
    centering_to_homography,
    centred_camera_pose,
    homography_to_grid,
    masks_to_centering,
    poses_to_relative,
    rotation_about_z,
    rotation_angle,
    transform_to_pose7,
)
from ..recipe import PairConfig, RenderConfig, View


def camera_angles(T_world_src: np.ndarray, T_world_candidates: np.ndarray) -> np.ndarray:
    """Relative rotation angles (rad) between one ``(4, 4)`` pose and ``(N, 4, 4)`` poses, from
    ``trace(R_src^T R) = 1 + 2 cos(angle)`` in float64 (about 1e-7 rad near 0 and pi)."""
    src = np.asarray(T_world_src[:3, :3], dtype=np.float64)
    candidates = np.asarray(T_world_candidates[:, :3, :3], dtype=np.float64)
    cosine = (np.einsum("ij,nij->n", src, candidates) - 1) / 2
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def check_rolls(rolls: int, config: PairConfig) -> None:
    """``ValueError`` unless ``rolls`` is 1, or more for centred views."""
    if rolls < 1 or (rolls > 1 and not config.centering):
        raise ValueError(f"rolls={rolls} must be 1, or more for a model trained on centred views")


def prepare_views(
    rgb: np.ndarray,
    mask: np.ndarray,
    T_world_cam: np.ndarray,
    render: RenderConfig,
    config: PairConfig,
    K: np.ndarray | Tensor | None = None,
    rolls: int = 1,
) -> dict[str, Tensor]:
    """The per-view half of a pair, batched over ``N`` views: ``rgb`` uint8 ``(N, H, W, 3)``,
    ``mask`` bool ``(N, H, W)``, ``T_world_cam`` ``(N, 4, 4)``, taken by a camera of OpenCV
    intrinsics ``K`` ``(3, 3)`` or ``(N, 3, 3)``; ``None``: the training renders' camera
    (``render.render_K``, ``H = W = render_size``).

    Returns ``image`` float ``(N, 3, h, w)`` in [0, 1] at ``image_size`` (centred when
    centering), ``mask`` of the fed image, ``T_world_cam``, ``T_world_view`` (the virtual
    camera when centred), ``scale`` (the centering zoom, 1 without) and ``centering`` (its
    rotation ``R_virtual_camera``, found from the mask alone). The views are first warped into
    the training camera (``render_K`` at ``render_size``; with centering, by the same warp),
    which is exact for a pinhole camera, then area-averaged down to ``image_size``.

    ``rolls`` > 1 (centering only): each view comes out ``rolls`` times, view by view, its
    virtual camera turned about its optical axis by ``2 pi k / rolls`` (``k = 0..rolls-1``,
    ``R_virtual_camera`` premultiplied by ``rotation_about_z``): the same centred view rolled in
    the image, for an estimate averaged over the rolls (``PoseEstimator``).
    """
    check_rolls(rolls, config)
    images = torch.from_numpy(np.array(rgb)).permute(0, 3, 1, 2).float() / 255
    masks = torch.from_numpy(np.array(mask))
    T_world_cam = torch.from_numpy(np.array(T_world_cam)).float()
    count = len(images)
    K_out = render.render_K
    K_in = K_out if K is None else torch.as_tensor(K, dtype=torch.float32).cpu()
    if K_in is not K_out and torch.allclose(K_in, K_out, rtol=1e-6, atol=1e-5):
        K, K_in = None, K_out  # the training camera itself (up to rounding)
    size = (render.render_size, render.render_size)
    if config.centering:
        # the zoom is set in the output camera's pixels
        target = config.object_size * render.render_size
        if K is not None:
            target = target * K_in[..., 0, 0].expand(count) / K_out[0, 0]
        centering = masks_to_centering(masks, K_in, target)
        scale, rotation = centering.scale, centering.rotation
        if rolls > 1:
            angles = torch.arange(rolls) * (2 * math.pi / rolls)
            rotation = (rotation_about_z(angles) @ rotation[:, None]).flatten(0, 1)
            K_in = K_in.expand(count, 3, 3).repeat_interleave(rolls, 0)
            scale, images, masks, T_world_cam = (
                value.repeat_interleave(rolls, 0) for value in (scale, images, masks, T_world_cam)
            )
            count *= rolls
        homography = centering_to_homography(K_in.expand(count, 3, 3), rotation, scale, K_out)
        T_world_view = centred_camera_pose(T_world_cam, rotation)
    else:
        T_world_view = T_world_cam
        scale, rotation = torch.ones(count), torch.eye(3).expand(count, 3, 3)
        homography = (K_out @ torch.linalg.inv(K_in)).expand(count, 3, 3)
    if (
        config.centering
        or tuple(images.shape[-2:]) != size
        or not torch.allclose(homography, torch.eye(3))
    ):
        grid = homography_to_grid(homography, tuple(images.shape[-2:]), size)  # one for both
        images = F.grid_sample(images, grid, mode="bilinear", align_corners=False)
        masks = F.grid_sample(masks[:, None].float(), grid, mode="nearest", align_corners=False)
        masks = masks[:, 0] > 0.5
    if render.supersample > 1:
        images = F.avg_pool2d(images, render.supersample)
        masks = F.avg_pool2d(masks[:, None].float(), render.supersample)[:, 0] > 0.5
    if config.mask_background:
        images = images * masks[:, None]
    return {
        "image": images,
        "mask": masks,
        "T_world_cam": T_world_cam,
        "T_world_view": T_world_view,
        "scale": scale,
        "centering": rotation,
    }


def prepared_to_pair(
    src: dict[str, Tensor],
    tar: dict[str, Tensor],
    object_index: int,
    render: RenderConfig,
    config: PairConfig,
) -> dict[str, Tensor]:
    """A training sample from two single views of ``prepare_views`` (an item of its batch);
    keys: ``image_src``, ``image_tar``, ``mask_src/tar``, ``T_world_cam_src/tar``,
    ``T_world_view_src/tar``, ``scale_src/tar``, ``centering_src/tar`` as there; ``pose`` ``(7,)``
    the 7-vector ``p`` of ``T_src_tar`` between the frames of the two images; ``angle`` its
    rotation angle (rad); ``object_index``; ``K`` the intrinsics of the fed images."""
    T_src_tar = poses_to_relative(src["T_world_view"], tar["T_world_view"])
    if config.centering:
        T_src_tar[:3, 3] = 0  # centred views differ by a rotation about the object only
    sample = {}
    for key in ("image", "T_world_cam", "T_world_view", "mask", "scale", "centering"):
        sample[f"{key}_src"], sample[f"{key}_tar"] = src[key], tar[key]
    return {
        **sample,
        "pose": transform_to_pose7(T_src_tar),
        "angle": rotation_angle(T_src_tar[:3, :3]),
        "object_index": torch.tensor(object_index),
        "K": render.K,
    }


def views_to_pair(
    view_src: View, view_tar: View, object_index: int, render: RenderConfig, config: PairConfig
) -> dict[str, Tensor]:
    """A training sample from two views, as ``prepared_to_pair`` describes it."""
    views = (view_src, view_tar)
    prepared = prepare_views(
        np.stack([v.rgb for v in views]),
        np.stack([v.mask for v in views]),
        np.stack([v.T_world_cam for v in views]),
        render,
        config,
    )
    src, tar = ({key: value[i] for key, value in prepared.items()} for i in range(2))
    return prepared_to_pair(src, tar, object_index, render, config)


def pick_in_range(angles: np.ndarray, config: PairConfig, rng: np.random.Generator) -> int:
    """Index of a random candidate whose angle is in range, else of the one nearest the range."""
    inside = np.flatnonzero(config.accepts_angle(angles))
    if len(inside):
        return int(rng.choice(inside))
    low, high = math.radians(config.min_angle_deg), math.radians(config.max_angle_deg)
    return int(np.argmin(np.maximum(low - angles, angles - high)))


def anchor_indices(T_world_cam: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` views among ``(N, 4, 4)`` camera poses whose camera rotation is
    nearest view 0's (view 0 first): an object's anchor views."""
    angles = camera_angles(np.asarray(T_world_cam[0]), np.asarray(T_world_cam))
    return np.argsort(angles, kind="stable")[: max(1, count)]


def draw_pair_indices(
    T_world_cam: np.ndarray,
    config: PairConfig,
    rng: np.random.Generator,
    lights: int = 0,
    anchor_views: int = 0,
) -> tuple[int, int]:
    """Indices of two distinct views among ``(N, 4, 4)`` camera poses whose relative rotation
    lies in the pair's range (else is the nearest to it); with ``lights``, view ``i`` is lit by
    light ``i mod lights`` and the two share one. With ``anchor_views``, the source is one of
    that many views nearest view 0 (``anchor_indices``), the target any view in range."""
    if anchor_views:
        source = int(rng.choice(anchor_indices(T_world_cam, anchor_views)))
    else:
        source = int(rng.integers(len(T_world_cam)))
    angles = camera_angles(np.asarray(T_world_cam[source]), np.asarray(T_world_cam))
    if lights:
        angles[np.arange(len(angles)) % lights != source % lights] = np.inf
    angles[source] = np.inf  # never pair a view with itself
    return source, pick_in_range(angles, config, rng)

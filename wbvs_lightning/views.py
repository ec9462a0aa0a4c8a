"""Images made ready for a net, shared by training (``data/``) and inference (``estimator``,
``masks``): a view warped and centred into the training camera and reduced to the model's input
(``prepare_views``), a current image brought to a target's light (``match_light``), and the
segmenter's input size, reduction and tensor layout.

Conventions: images are uint8 ``(N, H, W, 3)`` RGB, masks bool ``(N, H, W)``, poses OpenCV
``T_world_cam`` ``(N, 4, 4)``, intrinsics OpenCV ``K`` ``(3, 3)`` (``docs/conventions.md``).
"""

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .geometry import (
    centering_to_homography,
    centred_camera_pose,
    homography_to_grid,
    masks_to_centering,
    rotation_about_z,
)
from .recipe import PairConfig, RenderConfig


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


SIZE_MULTIPLE = 8  # the segmenters' input sides divide by this (the U-Net's poolings)


def input_size(height: int, width: int, size: int) -> tuple[int, int]:
    """The segmenter's input ``(h, w)`` for an image of ``height x width``: its longer side
    ``size``, the shorter scaled alike, both rounded to a multiple of ``SIZE_MULTIPLE``."""
    scale = size / max(height, width)
    return tuple(
        max(SIZE_MULTIPLE, SIZE_MULTIPLE * round(side * scale / SIZE_MULTIPLE))
        for side in (height, width)
    )


def reduce_rgb(rgb: np.ndarray, size: int) -> np.ndarray:
    """uint8 images ``(B, H, W, 3)`` area-averaged to the segmenter's input (``input_size``),
    uint8 ``(B, h, w, 3)``: what the bank stores and what inference feeds the net."""
    height, width = rgb.shape[1:3]
    shape = input_size(height, width, size)
    if shape == (height, width):
        return np.ascontiguousarray(rgb)
    images = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float()
    reduced = F.interpolate(images, size=shape, mode="area")
    return reduced.round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()


def images_to_tensor(rgb: np.ndarray) -> Tensor:
    """uint8 ``(B, h, w, 3)`` to float ``(B, 3, h, w)`` in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float().div_(255)


def reduce_to_focal(
    rgb: np.ndarray, mask: np.ndarray, K: Tensor, focal: float
) -> tuple[np.ndarray, np.ndarray, Tensor]:
    """A view ``(H, W, 3)`` / ``(H, W)`` of intrinsics ``K`` area-averaged so that its focal
    length is at most ``focal`` px (mask: more than half covered), with its new ``K``."""
    import cv2

    factor = float(K[0, 0]) / focal
    if factor <= 1 + 1e-6:
        return rgb, mask, K
    height, width = mask.shape
    size = (max(1, round(width / factor)), max(1, round(height / factor)))
    rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    mask = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
    K = torch.diag(torch.tensor([size[0] / width, size[1] / height, 1.0])) @ K
    return rgb, mask, K


MAX_LIGHT_GAIN = 4.0  # the most a channel is brightened or darkened by match_light
SURROUNDINGS = 0.5  # the ring match_light reads, in units of the object's sqrt(area) in px


def light_medians(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(B, 2, 3)`` per-channel medians of uint8 ``images`` ``(B, H, W, 3)`` over each object
    mask ``(B, H, W)`` (``[:, 0]``) and over the ring around it, ``SURROUNDINGS`` times the
    object's size wide (``[:, 1]``), sampled on a grid of about 128 px a side; NaN where a
    region holds no pixel."""
    import cv2

    step = max(1, min(images.shape[1:3]) // 128)
    images, masks = images[:, ::step, ::step], masks[:, ::step, ::step]
    medians = np.full((len(images), 2, 3), np.nan)
    for index, (image, mask) in enumerate(zip(images, masks, strict=True)):
        width = max(1, round(SURROUNDINGS * float(np.sqrt(mask.sum()))))
        kernel = np.ones((2 * width + 1, 2 * width + 1), np.uint8)
        ring = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & ~mask
        for region, pixels in enumerate((image[mask], image[ring])):
            for channel in range(3) if len(pixels) else ():
                counts = np.bincount(pixels[:, channel], minlength=256).cumsum()
                medians[index, region, channel] = np.searchsorted(counts, (len(pixels) + 1) / 2)
    return medians


def match_light(
    images: np.ndarray, masks: np.ndarray, reference: np.ndarray, reference_masks: np.ndarray
) -> np.ndarray:
    """``images`` ``(B, H, W, 3)`` uint8 brought to the light of ``reference`` (``(B, h, w, 3)``,
    or one for all), each colour channel scaled by one gain: a change of the light's
    intensity and colour temperature is, per channel, close to one gain (von Kries). The gain
    is what the object (``masks`` ``(B, H, W)`` against ``reference_masks``) and the ring of
    scene around it (mostly the table it stands on) agree on, channel by channel: the smaller
    of their two median ratios where both brighten or both darken, else none. A light change
    shows on both; another face of the object, or another surface behind it, shows on one only
    and is the view's, not the light's. Gains are clipped to ``1 / MAX_LIGHT_GAIN ..
    MAX_LIGHT_GAIN``; a region empty or black in a channel gives that channel no gain."""
    return match_light_medians(images, masks, light_medians(reference, reference_masks))


def match_light_medians(
    images: np.ndarray, masks: np.ndarray, reference_medians: np.ndarray
) -> np.ndarray:
    """``match_light`` against the reference's ``light_medians`` ``(B, 2, 3)`` (or one for
    all), for a reference that stays the same over many images."""
    import cv2

    medians = light_medians(images, masks)
    ratios = reference_medians / np.maximum(medians, 1)
    logs = np.log(np.clip(np.nan_to_num(ratios, nan=1.0), 1 / MAX_LIGHT_GAIN, MAX_LIGHT_GAIN))
    logs = np.where(medians < 1, 0.0, logs)
    agreed = np.where(logs[:, 0] * logs[:, 1] > 0, 1.0, 0.0) * np.sign(logs[:, 0])
    gains = np.exp(agreed * np.abs(logs).min(1))
    tables = np.clip(np.rint(np.arange(256)[:, None] * gains[:, None, :]), 0, 255)
    tables = tables.astype(np.uint8)[:, :, None, :]  # (B, 256, 1, 3): cv2.LUT's layout
    return np.stack([cv2.LUT(image, table) for image, table in zip(images, tables, strict=True)])

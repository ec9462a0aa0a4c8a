"""Turning two views of an object into a training pair ``(I_src, I_tar, p)``."""

import math

import numpy as np
import torch
from torch import Tensor

from ..geometry import poses_to_relative, rotation_angle, transform_to_pose7
from ..recipe import PairConfig, RenderConfig, View
from ..views import prepare_views


def camera_angles(T_world_src: np.ndarray, T_world_candidates: np.ndarray) -> np.ndarray:
    """Relative rotation angles (rad) between one ``(4, 4)`` pose and ``(N, 4, 4)`` poses, from
    ``trace(R_src^T R) = 1 + 2 cos(angle)`` in float64 (about 1e-7 rad near 0 and pi)."""
    src = np.asarray(T_world_src[:3, :3], dtype=np.float64)
    candidates = np.asarray(T_world_candidates[:, :3, :3], dtype=np.float64)
    cosine = (np.einsum("ij,nij->n", src, candidates) - 1) / 2
    return np.arccos(np.clip(cosine, -1.0, 1.0))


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

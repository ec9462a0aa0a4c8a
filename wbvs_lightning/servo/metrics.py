"""Servo metrics: ADD (metres), PCS_eps (share of episodes with ADD below eps), and the
success criteria of the peers: strict (ViT-VS: 1 cm and 1 deg), CNS's and ViT-VS's."""

import numpy as np
import torch
from torch import Tensor

from ..geometry import geodesic_angle, transform_invert, transform_points


def add_metric(
    T_world_cam_final: Tensor, T_world_cam_target: Tensor, points_world: Tensor
) -> Tensor:
    """ADD ``(B,)``: mean distance between the object's ``(N, 3)`` world points seen from the final
    and from the target camera, i.e. ``mean ||inv(T_final) x - inv(T_target) x||``."""
    seen_final = transform_points(transform_invert(T_world_cam_final), points_world)
    seen_target = transform_points(transform_invert(T_world_cam_target), points_world)
    return (seen_final - seen_target).norm(dim=-1).mean(-1)


def add_s_metric(
    T_world_cam_final: Tensor, T_world_cam_target: Tensor, points_world: Tensor
) -> Tensor:
    """ADD-S ``(B,)`` (the symmetric-object metric of PoseCNN's paper): the mean distance from
    each object point seen from the final camera to the nearest point seen from the target."""
    from scipy.spatial import cKDTree

    seen_final = transform_points(transform_invert(T_world_cam_final), points_world)
    seen_target = transform_points(transform_invert(T_world_cam_target), points_world)
    distances = [
        cKDTree(target.double().numpy()).query(final.double().numpy())[0].mean()
        for final, target in zip(seen_final, seen_target, strict=True)
    ]
    return torch.tensor(distances, dtype=seen_final.dtype)


def pose_errors(T_world_cam_final: Tensor, T_world_cam_target: Tensor) -> tuple[Tensor, Tensor]:
    """Rotation (rad) and translation (m) errors ``(B,)`` between final and target cameras."""
    rotation = geodesic_angle(T_world_cam_final[..., :3, :3], T_world_cam_target[..., :3, :3])
    translation = (T_world_cam_final[..., :3, 3] - T_world_cam_target[..., :3, 3]).norm(dim=-1)
    return rotation, translation


def strict_success(translation_error_m: float, rotation_error_deg: float) -> bool:
    """Strict success (ViT-VS, Felton et al.): the final camera within 1 cm and 1 deg of the
    target camera."""
    return translation_error_m < 0.01 and rotation_error_deg < 1.0


CNS_SHARE, CNS_DEG = 0.10, 10.0
VITVS_CUT = 0.10


def cns_success(
    translation_error_m: float, rotation_error_deg: float, target_distance_m: float
) -> bool:
    """CNS's success (Chen et al., its ``cns/benchmark``): the final translation error below
    10 % of the target camera's distance to the scene centre (here the object's centre) and
    the rotation error below 10 deg."""
    return translation_error_m < CNS_SHARE * target_distance_m and rotation_error_deg < CNS_DEG


def vitvs_success(
    translation_error_m: float,
    rotation_error_deg: float,
    start_translation_m: float,
    start_rotation_deg: float,
) -> bool:
    """ViT-VS's success: both errors cut by 90 % from the start (to at most a tenth of the start
    camera's translation and rotation from the target), or strict success."""
    cut = (
        translation_error_m <= VITVS_CUT * start_translation_m
        and rotation_error_deg <= VITVS_CUT * start_rotation_deg
    )
    return cut or strict_success(translation_error_m, rotation_error_deg)


def pcs(add: np.ndarray, eps: float | np.ndarray) -> np.ndarray | float:
    """PCS_eps: the share of ``add`` values strictly below each ``eps`` (failed episodes carry
    ``inf``, so they count as misses)."""
    add = np.asarray(add, dtype=np.float64)
    eps_array = np.atleast_1d(np.asarray(eps, dtype=np.float64))
    shares = (
        (add[None, :] < eps_array[:, None]).mean(axis=1) if len(add) else np.zeros(len(eps_array))
    )
    return float(shares[0]) if np.ndim(eps) == 0 else shares

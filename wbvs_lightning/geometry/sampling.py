"""Sampling of camera viewpoints on the upper hemisphere (world z-up)."""

import math

import torch
from torch import Tensor

from .camera import look_at_to_pose
from .rotations import axis_angle_to_matrix


def sample_hemisphere(
    n: int,
    generator: torch.Generator | None = None,
    min_elevation: float = 0.0,
    uniform_elevation: bool = False,
) -> Tensor:
    """``(n, 3)`` unit vectors area-uniform on the upper hemisphere above ``min_elevation`` rad,
    or with ``uniform_elevation`` uniform in elevation (denser towards the pole: above 70 deg
    a quarter of the directions from 10 deg, against 7 % of the area).

    Area-uniform on a sphere means ``z = cos(polar angle)`` is uniform (Archimedes), so ``z`` is
    drawn uniformly in ``[sin(min_elevation), 1]`` and the azimuth uniformly in ``[-pi, pi)``.
    """
    if not 0.0 <= min_elevation < 0.5 * math.pi:
        raise ValueError(f"min_elevation={min_elevation!r} rad must lie in [0, pi/2)")
    u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
    if uniform_elevation:
        z = torch.sin(min_elevation + (0.5 * math.pi - min_elevation) * u[:, 0])
    else:
        z_min = math.sin(min_elevation)
        z = z_min + (1 - z_min) * u[:, 0]
    azimuth = (2 * u[:, 1] - 1) * math.pi
    radial = (1 - z * z).clamp_min(0).sqrt()
    return torch.stack([radial * azimuth.cos(), radial * azimuth.sin(), z], -1).float()


def sample_roll(n: int, generator: torch.Generator | None = None) -> Tensor:
    """``(n,)`` roll angles uniform in ``[-pi, pi]``."""
    return (2 * torch.rand(n, generator=generator) - 1) * math.pi


def sample_camera_poses(
    n: int,
    center: Tensor,
    radius_range: tuple[float, float],
    lookat_jitter: float = 0.0,
    min_elevation: float = 0.0,
    generator: torch.Generator | None = None,
    uniform_elevation: bool = False,
) -> Tensor:
    """``(n, 4, 4)`` OpenCV camera poses ``T_world_cam`` around a ``(3,)`` world ``center``.

    Positions are area-uniform on the upper hemisphere (``sample_hemisphere``; or uniform in
    elevation) at a radius uniform in ``radius_range``;
    each camera looks at ``center`` plus a jitter uniform in a ball of radius ``lookat_jitter``
    (so raw views are not centred), with roll uniform in ``[-pi, pi]``.
    """
    low, high = radius_range
    if not 0 < low <= high:
        raise ValueError(f"radius_range={radius_range!r} must satisfy 0 < min <= max (metres)")
    directions = sample_hemisphere(n, generator, min_elevation, uniform_elevation)
    radii = low + (high - low) * torch.rand(n, 1, generator=generator)
    jitter_direction = torch.randn(n, 3, generator=generator)
    jitter_direction = jitter_direction / jitter_direction.norm(dim=-1, keepdim=True)
    jitter_radius = lookat_jitter * torch.rand(n, 1, generator=generator) ** (1 / 3)
    target = center + jitter_direction * jitter_radius
    return look_at_to_pose(center + directions * radii, target, sample_roll(n, generator))


def sample_poses_near(
    transform_world_cam: Tensor,
    center: Tensor,
    angle_range: tuple[float, float],
    n: int,
    generator: torch.Generator | None = None,
) -> Tensor:
    """``(n, 4, 4)`` poses made by turning the ``(4, 4)`` camera pose about the world point
    ``center`` by a random axis and an angle uniform in ``angle_range`` (radians).

    The relative rotation to the original camera has exactly that angle, and the camera keeps
    its distance to ``center``; callers filter out poses below the horizon.
    """
    axis = torch.randn(n, 3, generator=generator)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    low, high = angle_range
    angle = low + (high - low) * torch.rand(n, 1, generator=generator)
    rotation = axis_angle_to_matrix(axis * angle)
    turned = torch.zeros(n, 4, 4)
    turned[:, :3, :3] = rotation
    turned[:, :3, 3] = center - (rotation @ center[:, None])[..., 0]
    turned[:, 3, 3] = 1
    return turned @ transform_world_cam


def sample_tabletop_poses(
    n: int,
    center: Tensor,
    radius_range: tuple[float, float],
    elevation_range: tuple[float, float],
    roll_range: tuple[float, float],
    generator: torch.Generator | None = None,
) -> Tensor:
    """``(n, 4, 4)`` OpenCV camera poses ``T_world_cam`` as CNS's benchmark draws them: on a
    sphere about the ``(3,)`` world ``center`` at a radius uniform in ``radius_range``, an
    elevation uniform in ``elevation_range`` (radians above the table), any azimuth, looking at
    ``center`` with a roll uniform in ``roll_range`` (radians; 0: ``look_at_to_pose``'s)."""
    low, high = radius_range
    if not 0 < low <= high:
        raise ValueError(f"radius_range={radius_range!r} must satisfy 0 < min <= max (metres)")
    if not 0 <= elevation_range[0] <= elevation_range[1] <= 0.5 * math.pi:
        raise ValueError(f"elevation_range={elevation_range!r} must lie in [0, pi/2] rad")
    u = torch.rand(n, 4, generator=generator, dtype=torch.float64)
    radius = low + (high - low) * u[:, 0]
    elevation = elevation_range[0] + (elevation_range[1] - elevation_range[0]) * u[:, 1]
    azimuth = (2 * u[:, 2] - 1) * math.pi
    roll = roll_range[0] + (roll_range[1] - roll_range[0]) * u[:, 3]
    direction = torch.stack(
        [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()], -1
    )
    eye = center.double() + direction * radius[:, None]
    return look_at_to_pose(eye, center.double().expand_as(eye), roll).float()

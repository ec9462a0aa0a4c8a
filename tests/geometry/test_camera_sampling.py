import math

import pytest
import torch

from wbvs_lightning.geometry import (
    camera_points_to_pixels,
    intrinsics_from_fov,
    look_at_to_pose,
    pixels_to_rays,
    sample_camera_poses,
    sample_hemisphere,
    sample_roll,
    transform_invert,
    transform_points,
)


def ks_uniform(values: torch.Tensor, low: float, high: float) -> float:
    """Kolmogorov-Smirnov distance of ``values`` from the uniform law on [low, high]."""
    x = ((values.double().sort().values - low) / (high - low)).clamp(0, 1)
    n = len(x)
    ranks = torch.arange(1, n + 1, dtype=torch.float64)
    return float(torch.maximum(ranks / n - x, x - (ranks - 1) / n).max())


def test_intrinsics_from_fov():
    K = intrinsics_from_fov(math.radians(90), 200, 100)
    assert K[1, 1] == pytest.approx(50.0, rel=1e-5)
    assert (K[0, 2], K[1, 2]) == (100.0, 50.0)
    with pytest.raises(ValueError, match="fov_y"):
        intrinsics_from_fov(45.0, 64, 64)  # degrees by mistake


def test_look_at_points_optical_axis_at_target_with_image_up():
    eye = torch.tensor([[0.5, 0.0, 0.3], [0.0, 0.0, 0.6]])  # the second looks straight down
    target = torch.tensor([[0.0, 0.0, 0.1], [0.0, 0.0, 0.0]])
    T = look_at_to_pose(eye, target)
    R = T[:, :3, :3]
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-6)
    assert torch.allclose(torch.linalg.det(R), torch.ones(2), atol=1e-6)
    in_camera = transform_points(transform_invert(T), target[:, None])[:, 0]
    assert torch.allclose(in_camera[:, :2], torch.zeros(2, 2), atol=1e-6)
    assert (in_camera[:, 2] > 0).all()
    # a point above the target appears above the image centre (smaller v) at roll 0
    K = intrinsics_from_fov(math.radians(60), 64, 64)
    above = transform_points(transform_invert(T[:1]), torch.tensor([[[0.0, 0.0, 0.2]]]))
    assert camera_points_to_pixels(K, above)[0, 0, 1] < 32


def test_roll_rotates_about_optical_axis():
    eye, target = torch.tensor([[0.4, 0.1, 0.2]]), torch.zeros(1, 3)
    base = look_at_to_pose(eye, target)
    rolled = look_at_to_pose(eye, target, torch.tensor([0.7]))
    assert torch.allclose(rolled[:, :3, 2], base[:, :3, 2], atol=1e-6)
    cos = (rolled[:, :3, 0] * base[:, :3, 0]).sum()
    assert cos.item() == pytest.approx(math.cos(0.7), abs=1e-5)


def test_pixels_rays_round_trip():
    K = intrinsics_from_fov(math.radians(45), 64, 48)
    pixels = torch.rand(1, 100, 2) * torch.tensor([64.0, 48.0])
    assert torch.allclose(camera_points_to_pixels(K, pixels_to_rays(K, pixels)), pixels, atol=1e-4)


def test_hemisphere_is_area_uniform():
    g = torch.Generator().manual_seed(0)
    n = 20000
    d = sample_hemisphere(n, g)
    assert torch.allclose(d.norm(dim=-1), torch.ones(n), atol=1e-5)
    assert (d[:, 2] >= 0).all()
    critical = 1.95 / math.sqrt(n)  # KS at alpha = 0.001
    assert ks_uniform(d[:, 2], 0, 1) < critical  # Archimedes: z uniform <=> area uniform
    assert ks_uniform(torch.atan2(d[:, 1], d[:, 0]), -math.pi, math.pi) < critical
    # the test can fail: a sampler uniform in polar angle over-samples the pole
    polar = torch.rand(n, generator=g) * math.pi / 2
    assert ks_uniform(torch.cos(polar), 0, 1) > critical
    # min elevation cuts the band
    assert (sample_hemisphere(1000, g, math.radians(30))[:, 2] >= 0.5 - 1e-6).all()


def test_hemisphere_uniform_in_elevation():
    g = torch.Generator().manual_seed(2)
    n, low = 20000, math.radians(10)
    d = sample_hemisphere(n, g, low, uniform_elevation=True)
    assert torch.allclose(d.norm(dim=-1), torch.ones(n), atol=1e-5)
    elevation = torch.asin(d[:, 2].clamp(-1, 1))
    critical = 1.95 / math.sqrt(n)  # KS at alpha = 0.001
    assert ks_uniform(elevation, low, math.pi / 2) < critical
    assert ks_uniform(torch.atan2(d[:, 1], d[:, 0]), -math.pi, math.pi) < critical
    # a quarter above 70 deg, where the area-uniform sampler puts 7 %
    above = math.sin(math.radians(70))
    assert abs(float((d[:, 2] > above).double().mean()) - 0.25) < 0.02
    area = sample_hemisphere(n, g, low)
    assert abs(float((area[:, 2] > above).double().mean()) - 0.073) < 0.01


def test_roll_uniform_and_pose_sampling_ranges():
    g = torch.Generator().manual_seed(1)
    roll = sample_roll(20000, g)
    assert ks_uniform(roll, -math.pi, math.pi) < 1.95 / math.sqrt(20000)
    center = torch.tensor([0.0, 0.0, 0.1])
    T = sample_camera_poses(500, center, (0.4, 0.6), 0.05, 0.0, g)
    distance = (T[:, :3, 3] - center).norm(dim=-1)
    assert distance.min() >= 0.4 - 1e-5 and distance.max() <= 0.6 + 1e-5
    # the optical axis misses the centre by at most the jitter
    to_center = center - T[:, :3, 3]
    along = (to_center * T[:, :3, 2]).sum(-1, keepdim=True)
    miss = (to_center - along * T[:, :3, 2]).norm(dim=-1)
    assert miss.max() <= 0.05 + 1e-5 and miss.mean() > 0.005
    with pytest.raises(ValueError, match="radius_range"):
        sample_camera_poses(1, center, (0.6, 0.4))

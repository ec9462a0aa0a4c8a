import math

import numpy as np
import pytest
import torch

from wbvs_lightning.geometry import (
    centering_to_homography,
    centred_camera_pose,
    centred_pose_to_transform,
    homography_apply,
    homography_to_grid,
    intrinsics_from_fov,
    masks_to_centering,
    pixels_to_rays,
    random_rotation,
    rays_to_centering_rotation,
    rotation_translation_to_transform,
    transform_invert,
    transform_to_pose7,
    warp_images,
)


def mask_centroid_and_size(mask: torch.Tensor) -> tuple[torch.Tensor, float]:
    v, u = torch.nonzero(mask, as_tuple=True)
    return torch.stack([u.float().mean(), v.float().mean()]) + 0.5, math.sqrt(len(u))


def disc_mask(size: int, centre: tuple[float, float], radius: float) -> torch.Tensor:
    v, u = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    return ((u + 0.5 - centre[0]) ** 2 + (v + 0.5 - centre[1]) ** 2) < radius**2


def test_centering_rotation_takes_ray_to_optical_axis():
    rays = torch.nn.functional.normalize(torch.randn(50, 3) + torch.tensor([0, 0, 3.0]), dim=-1)
    R = rays_to_centering_rotation(rays)
    assert torch.allclose(
        (R @ rays[..., None])[..., 0], torch.tensor([0, 0, 1.0]).expand(50, 3), atol=1e-5
    )
    assert torch.allclose(torch.linalg.det(R), torch.ones(50), atol=1e-5)


def test_synthetic_off_centre_masks_are_centred():
    size = 96
    K = intrinsics_from_fov(math.radians(60), size, size)
    masks = torch.stack(
        [disc_mask(size, (20, 70), 12), disc_mask(size, (75, 30), 8), disc_mask(size, (48, 48), 20)]
    )
    centering = masks_to_centering(masks, K, target_size=40)
    warped = warp_images(masks[:, None].float(), centering.homography, mode="nearest")[:, 0] > 0.5
    for mask in warped:
        centroid, size_px = mask_centroid_and_size(mask)
        assert torch.linalg.norm(centroid - K[:2, 2]) < 1.0
        assert size_px == pytest.approx(40, rel=0.05)


def test_homography_inverse_round_trip():
    K = intrinsics_from_fov(math.radians(45), 64, 64)
    # small rotations keep the points in front of both cameras
    R = rays_to_centering_rotation(
        torch.nn.functional.normalize(torch.randn(8, 3) * 0.2 + torch.tensor([0, 0, 1.0]), dim=-1)
    )
    H = centering_to_homography(K.expand(8, 3, 3), R, torch.rand(8) + 0.5)
    pixels = torch.rand(8, 50, 2) * 64
    forward = homography_apply(H, pixels)
    assert torch.allclose(homography_apply(torch.linalg.inv(H), forward), pixels, atol=1e-3)
    # image round trip: warping by H then H^-1 restores the interior of a smooth image
    image = torch.linspace(0, 1, 64)[None, None, None].expand(8, 3, 64, 64).clone()
    identity_scale = centering_to_homography(
        K.expand(8, 3, 3), torch.eye(3).expand(8, 3, 3), torch.full((8,), 0.8)
    )
    back = warp_images(warp_images(image, identity_scale), torch.linalg.inv(identity_scale))
    assert torch.allclose(back[..., 8:-8, 8:-8], image[..., 8:-8, 8:-8], atol=2e-2)


def test_homography_to_grid_samples_each_output_pixel_centre_at_its_source():
    K = intrinsics_from_fov(math.radians(60), 48, 32)
    R = rays_to_centering_rotation(
        torch.nn.functional.normalize(torch.randn(4, 3) * 0.2 + torch.tensor([0, 0, 1.0]), dim=-1)
    )
    H = centering_to_homography(K.expand(4, 3, 3), R, torch.rand(4) + 0.5)
    grid = homography_to_grid(H, (32, 48), (20, 24))
    assert grid.shape == (4, 20, 24, 2)
    v, u = torch.meshgrid(torch.arange(20.0), torch.arange(24.0), indexing="ij")
    centres = torch.stack([u, v], -1).reshape(1, -1, 2).expand(4, -1, -1) + 0.5
    source = homography_apply(torch.linalg.inv(H), centres).reshape(4, 20, 24, 2)
    expected = 2 * source / torch.tensor([48.0, 32.0]) - 1
    torch.testing.assert_close(grid, expected, atol=1e-4, rtol=1e-4)
    # the identity samples every pixel at its own centre
    identity = homography_to_grid(torch.eye(3)[None], (32, 48))
    image = torch.rand(1, 3, 32, 48)
    sampled = torch.nn.functional.grid_sample(image, identity, align_corners=False)
    torch.testing.assert_close(sampled, image, atol=1e-5, rtol=0)


def test_virtual_camera_looks_along_the_centroid_ray():
    K = intrinsics_from_fov(math.radians(60), 64, 64)
    mask = disc_mask(64, (15, 40), 6)[None]
    centering = masks_to_centering(mask, K, 20, iterations=0)
    T = centred_camera_pose(torch.eye(4)[None], centering.rotation)
    ray = pixels_to_rays(K, centering.centroid[:, None])[:, 0]
    assert torch.allclose(T[0, :3, 2], ray[0], atol=1e-5)


def test_empty_mask_is_refused():
    K = intrinsics_from_fov(math.radians(60), 32, 32)
    with pytest.raises(ValueError, match="empty masks"):
        masks_to_centering(torch.zeros(2, 32, 32, dtype=torch.bool), K, 10)


def test_rendered_views_are_centred(rendered_views, small_render):
    K = small_render.render_K
    masks = torch.from_numpy(np.stack([view.mask for _, view in rendered_views]))
    target = 0.45 * small_render.render_size
    centering = masks_to_centering(masks, K, target)
    warped = warp_images(masks[:, None].float(), centering.homography, mode="nearest")[:, 0] > 0.5
    for mask in warped:
        centroid, size_px = mask_centroid_and_size(mask)
        assert torch.linalg.norm(centroid - K[:2, 2]) < 1.0
        assert size_px == pytest.approx(target, rel=0.05)


def test_centred_pose_to_transform_recovers_the_real_cameras():
    """Cameras at random poses that see a point ``c``: with each one's centering rotation (its
    ray to ``c`` onto the optical axis), ``p`` between the virtual cameras and zooms in
    proportion to the distances, the real ``T_a_b`` comes back (float64)."""
    generator = torch.Generator().manual_seed(0)
    count = 16
    centre = torch.tensor([0.1, -0.05, 0.3], dtype=torch.float64)
    rotations = random_rotation(2 * count, generator).double()
    # camera centres 0.3-0.9 m from c, each looking at it within 30 deg of its optical axis
    distances = 0.3 + 0.6 * torch.rand(2 * count, generator=generator, dtype=torch.float64)
    tilt = random_rotation(2 * count, generator).double()
    offsets = torch.nn.functional.normalize(
        torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64) + 0.5 * tilt[:, :, 0], dim=-1
    )
    rays_cam = offsets  # the direction of c in each camera's frame
    positions = centre - (rotations @ rays_cam[..., None])[..., 0] * distances[:, None]
    T_world_cam = rotation_translation_to_transform(rotations, positions)
    R_virtual_cam = rays_to_centering_rotation(rays_cam)
    T_world_virtual = centred_camera_pose(T_world_cam, R_virtual_cam)
    a, b = slice(0, count), slice(count, 2 * count)
    T_va_vb = transform_invert(T_world_virtual[a]) @ T_world_virtual[b]
    pose = transform_to_pose7(T_va_vb)
    pose[:, :3] = 0  # centred: rotation only
    zoom = distances / 0.5  # a farther object needs a larger zoom
    T_a_b = centred_pose_to_transform(
        pose, R_virtual_cam[a], R_virtual_cam[b], zoom[a], zoom[b], distances[a]
    )
    expected = transform_invert(T_world_cam[a]) @ T_world_cam[b]
    torch.testing.assert_close(T_a_b, expected, atol=1e-5, rtol=0)

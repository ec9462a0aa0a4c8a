import torch

from wbvs_lightning.geometry import (
    pose7_to_transform,
    poses_to_relative,
    random_rotation,
    rotation_translation_to_transform,
    transform_invert,
    transform_points,
    transform_to_pose7,
)


def random_transforms(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return rotation_translation_to_transform(random_rotation(n, g), torch.randn(n, 3, generator=g))


def test_relative_pose_composes_to_target():
    src, tar = random_transforms(256, 0), random_transforms(256, 1)
    T_src_tar = poses_to_relative(src, tar)
    assert torch.allclose(src @ T_src_tar, tar, atol=1e-5)
    # and through the 7-vector p
    p = transform_to_pose7(T_src_tar)
    assert p.shape == (256, 7)
    assert torch.allclose(src @ pose7_to_transform(p), tar, atol=1e-5)


def test_invert_and_pose7_round_trip():
    T = random_transforms(100, 2)
    eye = torch.eye(4).expand_as(T)
    assert torch.allclose(T @ transform_invert(T), eye, atol=1e-5)
    assert torch.allclose(pose7_to_transform(transform_to_pose7(T)), T, atol=1e-5)
    assert (transform_to_pose7(T)[:, 3] >= 0).all()


def test_transform_points_known_value():
    R = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 deg about z
    T = rotation_translation_to_transform(R, torch.tensor([1.0, 2, 3]))
    points = torch.tensor([[1.0, 0, 0], [0, 0, 1]])
    assert torch.allclose(transform_points(T, points), torch.tensor([[1.0, 3, 3], [1, 2, 4]]))

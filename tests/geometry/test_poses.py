import pytest
import torch

from wbvs_lightning.geometry import (
    pose7_to_transform,
    poses_to_relative,
    random_rotation,
    rotation_angle,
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
    assert torch.allclose(
        transform_points(T, points), torch.tensor([[1.0, 3, 3], [1, 2, 4]]), atol=1e-6
    )


def test_twist_round_trip_and_known_values():
    import math

    from wbvs_lightning.geometry import transform_to_twist, twist_to_transform

    T = random_transforms(200, 3).double()
    assert torch.allclose(twist_to_transform(transform_to_twist(T)), T, atol=1e-5)
    # a pure rotation of 90 deg about z, and a pure translation
    turn = twist_to_transform(torch.tensor([0.0, 0, 0, 0, 0, math.pi / 2], dtype=torch.float64))
    expected = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64)
    assert torch.allclose(turn[:3, :3], expected, atol=1e-12)
    assert torch.allclose(turn[:3, 3], torch.zeros(3, dtype=torch.float64), atol=1e-12)
    shift = twist_to_transform(torch.tensor([0.1, -0.2, 0.3, 0, 0, 0], dtype=torch.float64))
    assert torch.allclose(
        shift[:3, 3], torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64), atol=1e-12
    )


def test_interpolation_follows_the_screw_motion():
    import math

    from wbvs_lightning.geometry import axis_angle_to_matrix, transform_interpolate

    a, b = random_transforms(50, 4).double(), random_transforms(50, 5).double()
    ends = [transform_interpolate(a, b, torch.full((50,), f, dtype=torch.float64)) for f in (0, 1)]
    assert torch.allclose(ends[0], a, atol=1e-5) and torch.allclose(ends[1], b, atol=1e-5)
    # a camera at the origin orbiting the point 0.5 m ahead by 60 deg: half way it has turned
    # 30 deg and is still 0.5 m from that point
    eye = torch.eye(3, dtype=torch.float64)
    centre = torch.tensor([0.0, 0, 0.5], dtype=torch.float64)
    to_centre = rotation_translation_to_transform(eye, centre)
    turn = axis_angle_to_matrix(torch.tensor([0.0, math.pi / 3, 0], dtype=torch.float64))
    start = torch.eye(4, dtype=torch.float64)
    goal = (
        to_centre
        @ rotation_translation_to_transform(turn, 0 * centre)
        @ transform_invert(to_centre)
    )
    half = transform_interpolate(start, goal, torch.tensor(0.5, dtype=torch.float64))
    assert abs(math.degrees(float(rotation_angle(half[:3, :3]))) - 30) < 1e-6
    assert abs(float((half[:3, 3] - centre).norm()) - 0.5) < 1e-9
    assert float(half[:3, 3].norm()) > 0.1  # an arc, not the straight line's start


def test_geodesic_interpolation_slerps_the_rotation_and_follows_the_straight_line():
    from wbvs_lightning.geometry import geodesic_angle, transform_interpolate_geodesic

    a, b = random_transforms(50, 7).double(), random_transforms(50, 8).double()
    ends = [
        transform_interpolate_geodesic(a, b, torch.full((50,), f, dtype=torch.float64))
        for f in (0, 1)
    ]
    assert torch.allclose(ends[0], a, atol=1e-6) and torch.allclose(ends[1], b, atol=1e-6)
    fraction = torch.rand(50, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
    between = transform_interpolate_geodesic(a, b, fraction)
    angle = geodesic_angle(a[:, :3, :3], b[:, :3, :3])
    assert torch.allclose(
        geodesic_angle(a[:, :3, :3], between[:, :3, :3]), fraction * angle, atol=1e-6
    )
    assert torch.allclose(
        geodesic_angle(between[:, :3, :3], b[:, :3, :3]), (1 - fraction) * angle, atol=1e-6
    )
    line = a[:, :3, 3] + fraction[:, None] * (b[:, :3, 3] - a[:, :3, 3])
    assert torch.allclose(between[:, :3, 3], line, atol=1e-12)


def test_kabsch_recovers_a_known_transform():
    from wbvs_lightning.geometry import points_to_rigid_transform

    g = torch.Generator().manual_seed(6)
    T = random_transforms(20, 6).double()
    points_b = torch.randn(20, 30, 3, generator=g, dtype=torch.float64)
    points_a = transform_points(T, points_b)
    assert torch.allclose(points_to_rigid_transform(points_a, points_b), T, atol=1e-5)
    # a reflected point set still gives a proper rotation
    mirrored = points_b * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    R = points_to_rigid_transform(mirrored, points_b)[:, :3, :3]
    assert torch.allclose(torch.linalg.det(R), torch.ones(20, dtype=torch.float64), atol=1e-9)


def test_the_mean_of_transforms_is_their_common_rotation_and_mean_translation():
    from wbvs_lightning.geometry import rotation_about_z, transforms_to_mean

    T = random_transforms(5, 8).double()
    copies = T[:, None].expand(5, 3, 4, 4)
    torch.testing.assert_close(transforms_to_mean(copies), T, atol=1e-6, rtol=0)
    # turns of +-a about one axis average to none; the translations to their mean
    turns = rotation_about_z(torch.tensor([0.4, -0.4], dtype=torch.float64))
    spread = T[:, None].repeat(1, 2, 1, 1)
    spread[..., :3, :3] = T[:, None, :3, :3] @ turns
    spread[:, 0, :3, 3] += 0.1
    spread[:, 1, :3, 3] -= 0.3
    mean = transforms_to_mean(spread)
    torch.testing.assert_close(mean[:, :3, :3], T[:, :3, :3], atol=1e-6, rtol=0)
    torch.testing.assert_close(mean[:, :3, 3], T[:, :3, 3] - 0.1, atol=1e-6, rtol=0)
    # a common rotation in front of every transform comes out in front of their mean
    G = random_transforms(1, 9).double()[0, :3, :3]
    noisy = random_transforms(7, 10).double()
    turned = noisy.clone()
    turned[:, :3, :3] = G @ noisy[:, :3, :3]
    R = transforms_to_mean(noisy)[:3, :3]
    torch.testing.assert_close(transforms_to_mean(turned)[:3, :3], G @ R, atol=1e-6, rtol=0)
    torch.testing.assert_close(R @ R.T, torch.eye(3, dtype=torch.float64), atol=1e-6, rtol=0)
    assert float(torch.linalg.det(R)) == pytest.approx(1.0, abs=1e-6)


def test_a_bounded_move_stays_within_both_bounds_along_the_moves_own_path():
    import math

    from wbvs_lightning.geometry import (
        geodesic_angle,
        transform_interpolate,
        transform_to_bounded,
        transform_to_twist,
    )

    moves = random_transforms(200, 11).double()
    max_translation, max_angle = 0.4, math.radians(30)
    bounded = transform_to_bounded(moves, max_translation, max_angle)
    eye = torch.eye(4, dtype=torch.float64).expand_as(moves)
    assert (bounded[:, :3, 3].norm(dim=-1) <= max_translation + 1e-9).all()
    assert (geodesic_angle(eye[:, :3, :3], bounded[:, :3, :3]) <= max_angle + 1e-9).all()
    # the share is taken along the move: its rotation axis is the move's, and a move the
    # screw motion keeps within both bounds is that screw motion's share
    axes = transform_to_twist(moves)[:, 3:]
    bounded_axes = transform_to_twist(bounded)[:, 3:]
    cosine = torch.nn.functional.cosine_similarity(axes, bounded_axes, dim=-1)
    assert (cosine > 1 - 1e-9).all()
    angle = geodesic_angle(eye[:, :3, :3], moves[:, :3, :3])
    screw = transform_interpolate(eye, moves, (max_angle / angle).clamp(max=1))
    kept = screw[:, :3, 3].norm(dim=-1) <= max_translation
    assert kept.any() and torch.allclose(bounded[kept], screw[kept], atol=1e-9)
    # at least one bound is reached where the move exceeded it
    reached = (bounded[:, :3, 3].norm(dim=-1) > max_translation - 1e-6) | (
        geodesic_angle(eye[:, :3, :3], bounded[:, :3, :3]) > max_angle - 1e-6
    )
    assert reached.all()


def test_a_move_within_the_bounds_is_left_as_it_is():
    from wbvs_lightning.geometry import transform_to_bounded

    small = random_transforms(20, 12).double()
    small[:, :3, 3] *= 0.01
    assert torch.equal(transform_to_bounded(small, 1.0, 3.15), small)
    shift = torch.eye(4, dtype=torch.float64)
    shift[:3, 3] = torch.tensor([0.3, 0.0, 0.4])  # 0.5 m straight ahead and right
    half = transform_to_bounded(shift, 0.25, 1.0)
    assert torch.allclose(half[:3, 3], torch.tensor([0.15, 0.0, 0.2], dtype=torch.float64))

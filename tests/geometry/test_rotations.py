import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wbvs_lightning.geometry import (
    axis_angle_to_matrix,
    geodesic_angle,
    matrix_to_axis_angle,
    matrix_to_nearest_rotation,
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_angle,
    quaternion_canonical,
    quaternion_to_matrix,
    random_rotation,
    rotation_6d_to_matrix,
    rotation_angle,
)

quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: sum(x * x for x in q) > 1e-2
)


@settings(max_examples=200, deadline=None)
@given(quaternions)
def test_quaternion_matrix_round_trip(q):
    q = quaternion_canonical(torch.tensor(q, dtype=torch.float64))
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    assert torch.allclose(back, q, atol=1e-9)
    assert back[0] >= 0


def test_matrix_quaternion_round_trip_batch_and_orthonormal():
    R = random_rotation(1000, torch.Generator().manual_seed(0)).double()
    assert torch.allclose(
        R @ R.transpose(-1, -2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-6
    )
    assert torch.allclose(torch.linalg.det(R), torch.ones(1000, dtype=R.dtype), atol=1e-6)
    assert torch.allclose(quaternion_to_matrix(matrix_to_quaternion(R)), R, atol=1e-6)


def test_known_values():
    # 90 deg about z, (w, x, y, z) order
    q = torch.tensor([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    R = quaternion_to_matrix(q)
    expected = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert torch.allclose(R, expected, atol=1e-6)
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)
    # 180 deg about x: w = 0, canonical sign puts x positive
    flip = torch.diag(torch.tensor([1.0, -1, -1]))
    assert torch.allclose(matrix_to_quaternion(flip), torch.tensor([0.0, 1, 0, 0]), atol=1e-6)
    assert rotation_angle(flip).item() == pytest.approx(math.pi, abs=1e-5)


def test_axis_angle_round_trip_and_small_angles():
    v = torch.randn(500, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    v = v / v.norm(dim=-1, keepdim=True) * torch.rand(500, 1, dtype=torch.float64) * 3.1
    assert torch.allclose(matrix_to_axis_angle(axis_angle_to_matrix(v)), v, atol=1e-6)
    tiny = torch.tensor([[1e-10, 0, 0]], dtype=torch.float64)
    assert torch.allclose(axis_angle_to_matrix(tiny), torch.eye(3, dtype=torch.float64), atol=1e-9)


def test_geodesic_angle_matches_constructed_rotation():
    g = torch.Generator().manual_seed(2)
    base = random_rotation(100, g).double()
    angles = torch.rand(100, generator=g, dtype=torch.float64) * math.pi
    axes = torch.nn.functional.normalize(
        torch.randn(100, 3, generator=g, dtype=torch.float64), dim=-1
    )
    other = base @ axis_angle_to_matrix(axes * angles[:, None])
    assert torch.allclose(geodesic_angle(base, other), angles, atol=1e-5)
    qa, qb = matrix_to_quaternion(base), matrix_to_quaternion(other)
    assert torch.allclose(quaternion_angle(qa, -qb), angles, atol=1e-4)


def test_rotation_6d_round_trip_and_gram_schmidt():
    R = random_rotation(500, torch.Generator().manual_seed(3)).double()
    assert torch.allclose(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R, atol=1e-6)
    # any two independent vectors give a rotation whose first column is the first, normalised
    six = torch.randn(500, 6, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    built = rotation_6d_to_matrix(six)
    eye = torch.eye(3, dtype=torch.float64).expand_as(built)
    assert torch.allclose(built.transpose(-1, -2) @ built, eye, atol=1e-10)
    assert torch.allclose(torch.linalg.det(built), torch.ones(500, dtype=torch.float64))
    first = six[:, :3] / six[:, :3].norm(dim=-1, keepdim=True)
    assert torch.allclose(built[:, :, 0], first, atol=1e-10)
    # scaling either vector, or adding the first to the second, changes nothing
    moved = torch.cat([2 * six[:, :3], six[:, 3:] + 0.5 * six[:, :3]], -1)
    assert torch.allclose(rotation_6d_to_matrix(moved), built, atol=1e-10)


def test_nearest_rotation_of_a_scaled_or_noisy_rotation_is_that_rotation_and_proper():
    R = random_rotation(200, torch.Generator().manual_seed(7)).double()  # orthonormal to ~1e-6
    scales = torch.linspace(0.1, 5.0, 200, dtype=torch.float64)[:, None, None]
    assert torch.allclose(matrix_to_nearest_rotation(scales * R), R, atol=1e-5)
    noise = 1e-3 * torch.randn(200, 3, 3, generator=torch.Generator().manual_seed(8))
    near = matrix_to_nearest_rotation(R + noise.double())
    assert (rotation_angle(near.transpose(-1, -2) @ R) < 5e-3).all()  # a few times the noise
    # a reflection's nearest rotation is proper: determinant +1, not -1
    mirror = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    proper = matrix_to_nearest_rotation(R @ mirror)
    assert torch.allclose(torch.linalg.det(proper), torch.ones(200, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand_as(proper)
    assert torch.allclose(proper.transpose(-1, -2) @ proper, eye, atol=1e-10)

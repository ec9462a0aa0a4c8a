"""Depth images and the pinhole camera: back-projection, normals, projection, Jacobians."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wbvs_lightning.geometry import (
    depth_interior,
    depth_to_normals,
    depth_to_plane,
    depth_to_points,
    depth_to_surface_samples,
    pixels_to_points,
    plane_depth,
    points_to_interaction,
    points_to_pixels,
    points_to_twist_jacobian,
    twist_to_transform,
)

SIZE = 64
K = np.array([[90.0, 0, SIZE / 2 + 1.5], [0, 95.0, SIZE / 2 - 2.0], [0, 0, 1]])


def rays() -> np.ndarray:
    """``(H, W, 3)`` camera-frame rays with unit z through the pixel centres."""
    u, v = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T


points_in_view = st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.2, 2.0)).map(
    np.array
)


@settings(max_examples=50, deadline=None)
@given(st.lists(points_in_view, min_size=1, max_size=8))
def test_pixels_of_points_back_project_to_the_points_at_their_depth(points):
    points = np.stack(points)
    pixels = points_to_pixels(points, K)
    rows, columns = np.floor(pixels[:, 1]).astype(int), np.floor(pixels[:, 0]).astype(int)
    inside = (rows >= 1) & (rows < SIZE - 1) & (columns >= 1) & (columns < SIZE - 1)
    for i in range(len(points)):  # each point alone on its pixel and that pixel's neighbours
        near = (np.abs(rows - rows[i]) <= 2) & (np.abs(columns - columns[i]) <= 2)
        inside[i] &= not near[:i].any()
    depth = np.zeros((SIZE, SIZE), np.float32)
    depth[rows[inside], columns[inside]] = points[inside, 2]  # each point on its own pixel
    found, valid = pixels_to_points(pixels[inside], depth, depth > 0, K)
    np.testing.assert_allclose(found, points[inside], rtol=1e-6, atol=1e-6)
    assert not valid.any()  # a lone pixel is all outline: its depth is not trusted


def test_depth_to_points_projects_back_onto_its_pixel_centres():
    depth = np.random.default_rng(0).uniform(0.3, 1.5, (SIZE, SIZE))
    points = depth_to_points(depth, K)
    np.testing.assert_allclose(points[..., 2], depth, rtol=1e-12)
    u, v = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    pixels = points_to_pixels(points.reshape(-1, 3), K)
    np.testing.assert_allclose(pixels, np.stack([u, v], -1).reshape(-1, 2), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(points_in_view, st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_twist_jacobian_is_the_derivative_of_a_small_twist(point, direction):
    twist = 1e-6 * np.array(direction)
    moved = twist_to_transform(torch.from_numpy(twist)).numpy() @ np.append(point, 1.0)
    predicted = point + points_to_twist_jacobian(point[None])[0] @ twist
    np.testing.assert_allclose(moved[:3], predicted, atol=1e-11)


@settings(max_examples=30, deadline=None)
@given(points_in_view, st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_interaction_matrix_is_how_an_image_point_moves_with_the_camera(point, direction):
    """The camera moving by twist ``[v, w]`` moves a fixed point by ``-v - w x p`` in its frame."""
    twist = 1e-6 * np.array(direction)
    in_moved_camera = point - twist[:3] - np.cross(twist[3:], point)
    x, y = point[:2] / point[2]
    flow = in_moved_camera[:2] / in_moved_camera[2] - np.array([x, y])
    L = points_to_interaction(np.array([x]), np.array([y]), np.array([1 / point[2]]))[0]
    np.testing.assert_allclose(flow, L @ twist, atol=1e-10)


def test_surface_samples_lie_on_the_plane_with_its_normal_and_are_seeded():
    normal = np.array([0.2, 0.1, -1.0]) / np.linalg.norm([0.2, 0.1, -1.0])
    depth = (-0.6 / (rays() @ normal)).astype(np.float32)
    mask = np.ones((SIZE, SIZE), bool)
    points, normals = depth_to_surface_samples(depth, mask, K, 200, seed=3)
    assert len(points) == 200
    np.testing.assert_allclose(points @ normal, -0.6, atol=1e-5)
    np.testing.assert_allclose(normals, np.broadcast_to(normal, normals.shape), atol=1e-3)
    again, _ = depth_to_surface_samples(depth, mask, K, 200, seed=3)
    np.testing.assert_array_equal(points, again)
    assert len(depth_to_surface_samples(depth, np.zeros_like(mask), K, 200)[0]) == 0


def test_normals_of_a_tilted_plane_are_its_normal_and_stop_short_of_its_edge():
    normal = np.array([0.1, -0.1, -1.0]) / np.linalg.norm([0.1, -0.1, -1.0])  # faces the camera
    distance = -0.5  # the plane n . p = -0.5: 0.5 m away along its normal
    ray = rays()
    depth = (distance / (ray @ normal)).astype(np.float32)
    mask = np.ones((SIZE, SIZE), bool)
    mask[:, 40:] = False  # the object ends at column 40
    normals, valid = depth_to_normals(depth, mask, K)
    assert valid[10:-10, 10:30].all() and not valid[:, 37:].any()
    assert np.abs(normals[valid] - normal).max() < 1e-3


def test_back_projection_interpolates_depth_between_pixels_but_not_across_an_edge():
    u = np.arange(32) + 0.5  # pixel centres
    depth = np.tile(0.4 + 0.001 * u, (32, 1)).astype(np.float32)  # a plane tilted along u
    depth[:, 20:] += 0.1  # a step: another surface
    mask = np.ones((32, 32), bool)
    K = np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]])
    pixels = np.array([[5.25, 7.5], [10.8, 3.1], [19.9, 8.0]], np.float32)
    points, valid = pixels_to_points(pixels, depth, mask, K)
    assert valid.all()
    assert points[:2, 2] == pytest.approx(0.4 + 0.001 * pixels[:2, 0], abs=1e-6)  # on the plane
    assert points[2, 2] == pytest.approx(depth[8, 19], abs=1e-6)  # at the step: its own pixel


def test_depth_is_trusted_only_inside_the_masks_outline():
    mask = np.zeros((32, 32), bool)
    mask[8:24, 8:] = True  # an object cut by the image's right border
    depth = np.where(mask, 0.5, 0.9).astype(np.float32)  # the table behind it at 0.9 m
    interior = depth_interior(depth, mask)
    assert interior[9:23, 9:].all() and interior.sum() == 14 * 23  # the border column kept
    assert not interior[8].any() and not interior[:, 8].any() and not interior[23].any()
    np.testing.assert_array_equal(depth_interior(depth, mask, outline_px=0), mask)
    K = np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]])
    points, valid = pixels_to_points(
        np.array([[8.5, 15.5], [15.5, 15.5]], np.float32), depth, mask, K
    )
    assert valid.tolist() == [False, True]  # the outline's pixel, the inside's
    assert points[1, 2] == pytest.approx(0.5, abs=1e-6)


def tilted_table(distance: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The depth of a plane seen obliquely, ``distance`` m away along its normal, and the
    normal (facing the camera)."""
    normal = np.array([0.0, 0.6, -0.8])
    return (-distance / (rays() @ normal)).astype(np.float32), normal


@settings(max_examples=20, deadline=None)
@given(st.floats(0.3, 1.5), st.integers(0, 2**16))
def test_the_plane_under_an_object_is_found_among_outliers_and_holes(distance, seed):
    depth, _ = tilted_table(distance)
    rng = np.random.default_rng(seed)
    pixels = np.ones((SIZE, SIZE), bool)
    table = depth.copy()
    depth[20:40, 20:40] -= 0.05  # an object 5 cm in front of the table
    depth[rng.random(depth.shape) < 0.1] = 0  # holes
    plane = depth_to_plane(depth, pixels, 0.002, seed=seed)
    rows, columns = np.nonzero(pixels)
    np.testing.assert_allclose(plane_depth(plane, rows, columns), table[rows, columns], rtol=1e-4)


def test_no_plane_without_enough_depth_or_agreement_and_none_behind_the_camera():
    depth, _ = tilted_table()
    few = np.zeros((SIZE, SIZE), bool)
    few[0, :40] = True
    assert depth_to_plane(depth, few, 0.002) is None  # 40 pixels
    scattered = np.random.default_rng(0).uniform(0.3, 1.0, depth.shape).astype(np.float32)
    assert depth_to_plane(scattered, np.ones_like(few), 0.002) is None
    behind = np.array([0.0, 0.0, -1.0])  # 1 / z = -1: the plane z = -1 m
    assert np.isinf(plane_depth(behind, np.arange(3), np.arange(3))).all()

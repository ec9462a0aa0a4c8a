"""The fine stages' geometry: depth normals and the joint refinement of matches and depth."""

import math

import numpy as np
import pytest
import torch

from wbvs_lightning.geometry import depth_to_surface_samples, twist_to_transform
from wbvs_lightning.recipe import View
from wbvs_lightning.servo.fine import FeatureStage, PhotometricStage, joint_alignment

SIZE = 128
K = np.array([[220.0, 0, SIZE / 2], [0, 220.0, SIZE / 2], [0, 0, 1]])
# a box 0.5 m in front of frame b's camera, turned to show it three faces
BOX_CENTRE, BOX_HALF = np.array([0.0, 0.0, 0.5]), np.array([0.06, 0.05, 0.04])
BOX_ROTATION = twist_to_transform(torch.tensor([0.0, 0.0, 0.0, 0.5, 0.6, 0.2])).numpy()[:3, :3]


def rays() -> np.ndarray:
    """``(H, W, 3)`` camera-frame rays with unit z through the pixel centres."""
    u, v = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T


def render_box(T_b_cam: np.ndarray) -> View:
    """Depth and mask of the box (frame b) seen by a camera at ``T_b_cam``, ray cast (slabs)."""
    direction = rays() @ T_b_cam[:3, :3].T @ BOX_ROTATION
    origin = (T_b_cam[:3, 3] - BOX_CENTRE) @ BOX_ROTATION
    with np.errstate(divide="ignore"):
        low, high = (-BOX_HALF - origin) / direction, (BOX_HALF - origin) / direction
    near = np.minimum(low, high).max(-1)
    far = np.maximum(low, high).min(-1)
    mask = (near < far) & (near > 0)  # unit-z rays: the ray parameter is the depth
    rgb = np.zeros((SIZE, SIZE, 3), np.uint8)
    return View(rgb, mask, np.where(mask, near, 0).astype(np.float32), T_b_cam.astype(np.float32))


def angle_deg(T: np.ndarray, T_true: np.ndarray) -> float:
    relative = np.linalg.inv(T_true) @ T
    return math.degrees(math.acos(np.clip((np.trace(relative[:3, :3]) - 1) / 2, -1, 1)))


def test_joint_alignment_corrects_matches_that_a_light_shifted_by_pixels():
    """Matched pixels all 3 px off (a changed light moves the keypoints) mislead the fit on
    the matches alone by about 0.8 deg; with the box's depth surface it lands within 0.3 deg
    (the depth alone, quantised to these coarse pixels, reaches about 0.06)."""
    T_b_a = twist_to_transform(torch.tensor([0.01, -0.005, 0.01, 0.0, 0.035, 0.01])).numpy()
    target, current = render_box(np.eye(4)), render_box(T_b_a)
    T_a_b = np.linalg.inv(T_b_a)
    rng = np.random.default_rng(0)
    rows, columns = np.nonzero(target.mask)
    pick = rng.choice(len(rows), 40, replace=False)
    points_b = rays()[rows[pick], columns[pick]] * target.depth[rows[pick], columns[pick], None]
    moved = points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]
    pixels_a = moved[:, :2] / moved[:, 2:] @ K[:2, :2].T + K[:2, 2]
    pixels_a = pixels_a + np.array([3.0, 0.0]) + rng.normal(0, 0.2, pixels_a.shape)
    start = twist_to_transform(torch.tensor([0.005, 0.0, 0.0, 0.02, 0.0, 0.0])).numpy() @ T_a_b
    surface = depth_to_surface_samples(target.depth, target.mask, K, 2000)
    args = (start, surface, current, K, points_b, pixels_a)
    matches_only, support = joint_alignment(*args, 0.002, 1.0, min_surface_points=10**6)
    both, support_both = joint_alignment(*args, 0.002, 1.0)
    assert support < 10**6 and angle_deg(matches_only, T_a_b) > 0.5
    assert support_both > 1000 and angle_deg(both, T_a_b) < 0.3
    assert np.linalg.norm(both[:3, 3] - T_a_b[:3, 3]) < 0.003


def test_the_feature_stage_refines_with_depth_and_forgets_the_target_surface_with_k():
    stage = FeatureStage(K)
    target = render_box(np.eye(4))
    first = stage.target_surface(target)
    assert stage.target_surface(target) is first  # one target: sampled once
    stage.set_intrinsics(K * np.array([[1.02], [1.02], [1.0]]))
    assert stage.target_surface(target) is not first
    with pytest.raises(ValueError, match="depth_sigma_m=-1"):
        FeatureStage(K, depth_sigma_m=-1)


def test_the_photometric_stage_forgets_its_prepared_target_with_k():
    stage = PhotometricStage(K)
    target = render_box(np.eye(4))
    first = stage.target_image(target)
    assert stage.target_image(target) is first
    stage.set_intrinsics(K * np.array([[1.02], [1.02], [1.0]]))
    assert stage.target_image(target)["focal"] == pytest.approx(1.02 * first["focal"])

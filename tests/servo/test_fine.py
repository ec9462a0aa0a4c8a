"""The fine stages: depth normals, the joint refinement of matches and depth, the photometric
cost, and the chain that polishes with it."""

import math

import numpy as np
import pytest
import torch

from wbvs_lightning.geometry import depth_to_surface_samples, twist_to_transform
from wbvs_lightning.recipe import View
from wbvs_lightning.servo.fine import (
    FeatureStage,
    PhotometricStage,
    PolishingChain,
    joint_alignment,
)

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


def textured_view(shift_px: int = 0, gain: float = 1.0, seed: int = 0) -> View:
    """A flat square of smooth random print 0.5 m away (``SIZE`` px), its print moved
    ``shift_px`` to the right and its grey levels times ``gain``."""
    import cv2

    noise = np.random.default_rng(seed).uniform(0, 255, (SIZE, SIZE)).astype(np.float32)
    print_ = cv2.GaussianBlur(noise, (0, 0), 2.0)
    print_ = (print_ - print_.mean()) / print_.std() * 40 + 120
    grey = np.clip(np.roll(print_, shift_px, axis=1) * gain, 0, 255).astype(np.uint8)
    mask = np.zeros((SIZE, SIZE), bool)
    mask[24:104, 24:104] = True
    depth = np.where(mask, 0.5, 0).astype(np.float32)
    return View(np.repeat(grey[..., None], 3, -1), mask, depth, np.eye(4, dtype=np.float32))


def test_the_photometric_cost_is_motion_not_light_and_leaves_the_stage_as_it_was():
    stage = PhotometricStage(K)
    target = textured_view()
    assert stage.cost(target, target) == pytest.approx(0.0, abs=1e-9)
    assert stage.cost(textured_view(gain=0.7), target) < 0.01  # a dimmer light: alike
    assert stage.cost(textured_view(shift_px=3), target) > 0.1  # the print moved
    assert math.isinf(stage.last_cost) and stage.mu == stage.mu0  # no step was taken
    far = textured_view()
    far.mask[:] = False
    far.mask[:8, :8] = True
    assert stage.cost(far, target) is None  # the masks barely overlap


class StubStage:
    """A fine stage that answers a fixed pose, as settled and small as it is told."""

    local, doubtful = False, False

    def __init__(self, name: str, pose_x: float, settled: bool = True, small: bool = True):
        self.name, self.settled, self.small = name, settled, small
        self.pose = np.eye(4, dtype=np.float32)
        self.pose[0, 3] = pose_x
        self.costs: list[float] = []
        self.resets = 0
        self.answers: bool = True

    def reset(self) -> None:
        self.resets += 1

    def set_intrinsics(self, K: np.ndarray) -> None:
        pass

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        return self.pose if self.answers else None

    def cost(self, current: View, target: View) -> float | None:
        return self.costs[0] if self.costs and self.answers else None


def test_the_photometric_stage_polishes_a_features_end_on_a_view_unlike_the_target():
    target = textured_view()
    unlike = textured_view(seed=1)  # another print: the image check disagrees
    features, photometric = StubStage("features", 1.0), StubStage("photometric", 2.0)
    chain = PolishingChain(features, photometric)
    photometric.costs = [0.01]  # the target's light
    assert chain.next_camera_pose(target, target)[0, 3] == 1.0  # the image agrees: it stops
    assert chain.next_camera_pose(unlike, target)[0, 3] == 2.0 and chain.polishing
    assert chain.acting is photometric and photometric.resets == 1
    assert chain.next_camera_pose(target, target)[0, 3] == 2.0  # it polishes on while it can
    photometric.answers = False
    assert chain.next_camera_pose(unlike, target)[0, 3] == 1.0 and not chain.polishing
    photometric.answers = True
    photometric.costs = [0.3]  # a changed light: the photometric optimum is not the target
    assert chain.next_camera_pose(unlike, target)[0, 3] == 1.0 and not chain.polishing
    photometric.costs = [0.01]
    features.small = False  # a move that is not the last one
    assert chain.next_camera_pose(unlike, target)[0, 3] == 1.0 and not chain.polishing
    chain.polishing = True
    chain.reset()
    assert not chain.polishing

import math

import numpy as np
import pytest
import torch

from wbvs_lightning.data import OnlineSource, PairConfig, views_to_pair
from wbvs_lightning.data.pairs import anchor_indices, camera_angles, draw_pair_indices
from wbvs_lightning.geometry import (
    geodesic_angle,
    pose7_to_transform,
    quaternion_to_matrix,
    rotation_about_z,
    rotation_angle,
)


def make_pairs(renderer, config: PairConfig, count: int = 6, seed: int = 0):
    source = OnlineSource(renderer.objects, renderer.config)
    source.renderer = renderer  # reuse the session's scene
    rng = np.random.default_rng(seed)
    pairs = []
    for i in range(count):
        view_src, view_tar = source.draw_pair(i % len(renderer.objects), config, rng)
        pairs.append(
            views_to_pair(view_src, view_tar, i % len(renderer.objects), renderer.config, config)
        )
    return pairs


def test_uncentred_pose_composes_real_cameras(renderer):
    for pair in make_pairs(renderer, PairConfig(centering=False)):
        T = pair["T_world_cam_src"] @ pose7_to_transform(pair["pose"])
        assert torch.allclose(T, pair["T_world_cam_tar"], atol=1e-5)
        assert torch.equal(pair["T_world_view_src"], pair["T_world_cam_src"])
        assert pair["scale_src"] == 1


def test_centred_pose_is_the_virtual_cameras_rotation(renderer):
    config = PairConfig(centering=True, object_size=0.45)
    for pair in make_pairs(renderer, config):
        assert torch.equal(pair["pose"][:3], torch.zeros(3))
        R = pair["T_world_view_src"][:3, :3] @ pose7_to_transform(pair["pose"])[:3, :3]
        assert torch.allclose(R, pair["T_world_view_tar"][:3, :3], atol=1e-5)
        # both virtual cameras share the real camera centres
        assert torch.allclose(
            pair["T_world_view_src"][:3, 3], pair["T_world_cam_src"][:3, 3], atol=1e-6
        )
        size = renderer.config.image_size
        for key in ("mask_src", "mask_tar"):
            v, u = torch.nonzero(pair[key], as_tuple=True)
            centroid = torch.stack([u.float().mean(), v.float().mean()]) + 0.5
            assert torch.linalg.norm(centroid - size / 2) < 1.0
            assert math.sqrt(len(u)) == pytest.approx(0.45 * size, rel=0.05)
        assert pair["angle"] == pytest.approx(
            float(rotation_angle(pose7_to_transform(pair["pose"])[:3, :3])), abs=1e-4
        )


def test_angle_range_is_respected(renderer):
    config = PairConfig(centering=False, min_angle_deg=40, max_angle_deg=60)
    angles = [math.degrees(float(p["angle"])) for p in make_pairs(renderer, config, 8)]
    assert all(40 <= a <= 60 for a in angles), angles


def test_mask_background_keeps_only_the_object(renderer):
    for pair in make_pairs(renderer, PairConfig(centering=False, mask_background=True), 3):
        assert (pair["image_src"][:, ~pair["mask_src"]] == 0).all()
        assert pair["image_src"][:, pair["mask_src"]].mean() > 0.05


def test_camera_angles_match_the_geodesic_angle():
    generator = torch.Generator().manual_seed(0)
    quaternions = torch.nn.functional.normalize(torch.randn(64, 4, generator=generator), dim=-1)
    poses = torch.eye(4).repeat(64, 1, 1)
    poses[:, :3, :3] = quaternion_to_matrix(quaternions)
    angles = camera_angles(poses[0].numpy(), poses.numpy())
    expected = geodesic_angle(poses[:1, :3, :3].expand(64, 3, 3), poses[:, :3, :3]).numpy()
    assert angles[0] == pytest.approx(0, abs=1e-6)
    assert angles == pytest.approx(expected, abs=1e-4)  # the reference is float32
    # known values: a half turn and a quarter turn about z
    turns = np.eye(4)[None].repeat(2, 0)
    turns[0, :2, :2] = [[-1, 0], [0, -1]]
    turns[1, :2, :2] = [[0, -1], [1, 0]]
    assert camera_angles(np.eye(4), turns) == pytest.approx([math.pi, math.pi / 2], abs=1e-9)


def test_anchored_pairs_start_among_the_views_nearest_view_0():
    generator = torch.Generator().manual_seed(1)
    quaternions = torch.nn.functional.normalize(torch.randn(200, 4, generator=generator), dim=-1)
    poses = np.eye(4)[None].repeat(200, 0)
    poses[:, :3, :3] = quaternion_to_matrix(quaternions.double()).numpy()
    angles = camera_angles(poses[0], poses)
    anchors = anchor_indices(poses, 10)
    assert anchors[0] == 0 and len(set(anchors.tolist())) == 10
    assert angles[anchors].max() <= np.sort(angles)[9] + 1e-12  # the 10 nearest, no others
    config = PairConfig(centering=False, min_angle_deg=30, max_angle_deg=150)
    rng = np.random.default_rng(0)
    for _ in range(50):
        source, target = draw_pair_indices(poses, config, rng, anchor_views=10)
        assert source in anchors and target != source
        assert math.degrees(camera_angles(poses[source], poses[target : target + 1])[0]) >= 30
    free = {draw_pair_indices(poses, config, rng)[0] for _ in range(50)}
    assert not free <= set(anchors.tolist())  # without anchors any view starts a pair


def test_bad_pair_values():
    with pytest.raises(ValueError, match="object_size"):
        PairConfig(object_size=2.0)
    with pytest.raises(ValueError, match="min_angle_deg"):
        PairConfig(min_angle_deg=90, max_angle_deg=30)


def test_rolled_copies_turn_the_centred_view_about_its_axis(renderer):
    from wbvs_lightning.views import prepare_views

    view = renderer.sample_view(0, np.random.default_rng(3))
    config = PairConfig(centering=True, object_size=0.45)
    args = (view.rgb[None], view.mask[None], view.T_world_cam[None], renderer.config, config)
    single, rolled = prepare_views(*args), prepare_views(*args, rolls=4)
    assert rolled["image"].shape[0] == 4 and rolled["centering"].shape == (4, 3, 3)
    torch.testing.assert_close(rolled["image"][:1], single["image"], atol=1e-6, rtol=0)
    for k in range(1, 4):
        # a quarter turn of the virtual camera is a quarter turn of the centred image
        turned = torch.rot90(single["image"][0], -k, dims=(1, 2))
        assert (rolled["image"][k] - turned).abs().mean() < 2e-3
        assert (rolled["mask"][k] != torch.rot90(single["mask"][0], -k)).float().mean() < 0.01
        axis_k, axis_0 = rolled["T_world_view"][k, :3, 2], single["T_world_view"][0, :3, 2]
        torch.testing.assert_close(axis_k, axis_0, atol=1e-5, rtol=0)  # still on the object
        between = single["T_world_view"][0, :3, :3].T @ rolled["T_world_view"][k, :3, :3]
        turn = rotation_about_z(torch.tensor(-k * math.pi / 2))
        torch.testing.assert_close(between, turn, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="rolls"):
        prepare_views(*args[:4], PairConfig(centering=False), rolls=2)
    with pytest.raises(ValueError, match="rolls"):
        prepare_views(*args, rolls=0)

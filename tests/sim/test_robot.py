import numpy as np
import pytest
import torch

from wbvs_lightning.sim.kinematics import (
    HOME_Q,
    PANDA_ENV_VAR,
    T_HAND_CAM,
    PandaKinematics,
    lowest_hand_height,
    panda_urdf_path,
)
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig


@pytest.fixture(scope="module")
def kinematics():
    return PandaKinematics()


def random_joints(kinematics, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    span = kinematics.upper - kinematics.lower
    return kinematics.lower + 0.1 * span + 0.8 * span * torch.rand(n, 7, generator=g)


def test_forward_kinematics_agrees_with_sapien(kinematics, assets):
    scene = PandaScene(assets[0], RobotSceneConfig(image_size=32))
    for q in [torch.tensor(HOME_Q), *random_joints(kinematics, 3, 0)]:
        view = scene.render(q.numpy())
        assert np.abs(kinematics.hand_pose(q[None])[0].numpy() - scene.hand_pose()).max() < 1e-5
        assert np.abs(kinematics.camera_pose(q[None])[0].numpy() - view.T_world_cam).max() < 1e-5


def test_home_view_sees_the_object(assets):
    view = PandaScene(assets[0], RobotSceneConfig(image_size=48)).render(np.array(HOME_Q))
    assert 0.02 < view.mask.mean() < 0.6
    assert view.depth[view.mask].min() > 0.1


def test_ik_round_trip(kinematics):
    q = random_joints(kinematics, 8, 1)
    target = kinematics.camera_pose(q)
    result = kinematics.solve_camera(target, q_seed=torch.tensor(HOME_Q))
    assert result.success.float().mean() >= 0.75  # random configurations include awkward ones
    reached = kinematics.camera_pose(result.q)
    ok = result.success
    assert (reached[ok, :3, 3] - target[ok, :3, 3]).norm(dim=-1).max() < 2e-3
    assert ((result.q >= kinematics.lower - 1e-4) & (result.q <= kinematics.upper + 1e-4)).all()


def test_unreachable_pose_is_reported_not_raised(kinematics):
    far = kinematics.camera_pose(torch.tensor([HOME_Q]))
    far[:, :3, 3] += torch.tensor([2.0, 0.0, 0.0])
    result = kinematics.solve_camera(far)
    assert not result.success.item() and result.position_error.item() > 0.5


def test_missing_robot_description(tmp_path, monkeypatch):
    monkeypatch.setenv(PANDA_ENV_VAR, str(tmp_path / "panda.urdf"))
    with pytest.raises(FileNotFoundError, match=PANDA_ENV_VAR):
        panda_urdf_path()


def test_numpy_kinematics_agree_with_pytorch_kinematics(kinematics):
    for q in random_joints(kinematics, 4, 2).double().numpy():
        hand, jacobian = kinematics.hand_pose_and_jacobian(q)
        expected = kinematics.hand_pose(torch.from_numpy(q)[None])[0].double().numpy()
        assert np.abs(hand - expected).max() < 1e-5
        # the Jacobian against finite differences of position and orientation
        step = 1e-6
        for joint in range(7):
            moved = q.copy()
            moved[joint] += step
            shifted, _ = kinematics.hand_pose_and_jacobian(moved)
            linear = (shifted[:3, 3] - hand[:3, 3]) / step
            turn = shifted[:3, :3] @ hand[:3, :3].T
            angular = np.array(
                [turn[2, 1] - turn[1, 2], turn[0, 2] - turn[2, 0], turn[1, 0] - turn[0, 1]]
            )
            assert np.abs(linear - jacobian[:3, joint]).max() < 1e-4
            assert np.abs(angular / (2 * step) - jacobian[3:, joint]).max() < 1e-4


def test_local_ik_reaches_a_nearby_pose_far_below_the_tolerance(kinematics):
    q = np.array(HOME_Q)
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double().numpy()
    goal = start.copy()
    goal[:3, 3] += [0.02, -0.01, 0.015]
    solution, reached = kinematics.solve_camera_local(goal, q)
    camera = kinematics.camera_pose(torch.from_numpy(solution)[None])[0].double().numpy()
    assert reached and np.abs(camera[:3, 3] - goal[:3, 3]).max() < 1e-4
    assert np.abs(camera[:3, :3] - goal[:3, :3]).max() < 1e-4
    far = start.copy()
    far[:3, 3] += [2.0, 0.0, 0.0]
    assert not kinematics.solve_camera_local(far, q)[1]


def test_a_solver_breakdown_is_reported_per_pose(kinematics, monkeypatch):
    """A singular system inside pytorch-kinematics marks that pose unreachable, not the batch."""
    poses = kinematics.camera_pose(random_joints(kinematics, 3, 4))
    original = kinematics._solve

    def breaks_on_the_second(T_base_hand, q_seed):
        if any(
            torch.allclose(T, poses[1] @ torch.linalg.inv(T_HAND_CAM), atol=1e-6)
            for T in T_base_hand
        ):
            raise torch.linalg.LinAlgError(
                "linalg.solve: The solver failed because the input matrix is singular."
            )
        return original(T_base_hand, q_seed)

    monkeypatch.setattr(kinematics, "_solve", breaks_on_the_second)
    result = kinematics.solve_camera(poses)
    assert result.success.tolist()[1] is False and len(result.success) == 3
    assert result.success[[0, 2]].any()


def test_leaving_the_arm_out_changes_no_pixel_of_the_shipped_episodes(assets):
    """``render_robot: false`` (the default) is only a saving: over a sample of the shipped
    episodes' start and target views the images are identical with the arm drawn."""
    from dataclasses import replace

    from wbvs_lightning.data.datamodule import DEFAULT_OBJECTS
    from wbvs_lightning.servo.episodes import load_episodes

    episodes, scene = load_episodes("ycb6.json", DEFAULT_OBJECTS, ["003_cracker_box"])
    small = replace(scene, image_size=96)
    without = PandaScene(assets[0], small)
    drawn = PandaScene(assets[0], replace(small, render_robot=True))
    for episode in episodes[:3]:
        for q in (episode.q_start, episode.q_target):
            a, b = without.render(np.array(q)), drawn.render(np.array(q))
            assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    hidden = [
        component.is_enabled
        for link in without._robot.get_links()
        for component in link.entity.components
        if type(component).__name__ == "RenderBodyComponent"
    ]
    assert hidden and not any(hidden)


def test_batched_kinematics_match_the_single_ones_and_restarts_reach_far_poses(kinematics):
    q = random_joints(kinematics, 6, 7).double().numpy()
    hands, jacobians = kinematics.hand_pose_and_jacobian(q)
    for one, hand, jacobian in zip(q, hands, jacobians, strict=True):
        single_hand, single_jacobian = kinematics.hand_pose_and_jacobian(one)
        assert np.abs(single_hand - hand).max() < 1e-12
        assert np.abs(single_jacobian - jacobian).max() < 1e-12
    targets = kinematics.camera_pose(q)
    solutions, reached = kinematics.solve_camera_restarting(targets, np.array(HOME_Q))
    assert reached.all()
    assert np.abs(kinematics.camera_pose(solutions) - targets).max() < 2e-3
    assert kinematics.within_limits(torch.from_numpy(solutions)).all()
    local, local_reached = kinematics.solve_camera_local(targets, np.array(HOME_Q))
    assert local.shape == (6, 7) and local_reached.shape == (6,)


def test_lowest_hand_height_of_known_poses_and_of_the_arm():
    up = np.eye(4)  # the camera looks up (+z): the fingertips are above it, the camera lowest
    up[2, 3] = 0.3
    down = np.diag([1.0, -1.0, -1.0, 1.0])  # looks down: the fingertips 8.34 cm below it
    down[2, 3] = 0.3
    heights = lowest_hand_height(np.stack([up, down]))
    assert heights.shape == (2,)
    assert heights == pytest.approx([0.3, 0.3 + 0.02 - 0.1034], abs=1e-9)
    # the same points as forward kinematics puts them, at the home joints
    kinematics = PandaKinematics()
    hand = kinematics.hand_pose(torch.tensor([HOME_Q]))[0].double().numpy()
    tips = hand[:3, :3] @ np.array([[0, 0.04, 0.1034], [0, -0.04, 0.1034]]).T + hand[:3, 3:]
    camera = kinematics.camera_pose(np.array(HOME_Q))
    assert lowest_hand_height(camera) == pytest.approx(min(tips[2].min(), camera[2, 3]), abs=1e-5)

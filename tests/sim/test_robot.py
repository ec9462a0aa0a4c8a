import numpy as np
import pytest
import torch

from wbvs_lightning.sim.robot import (
    HOME_Q,
    PANDA_ENV_VAR,
    PandaKinematics,
    PandaScene,
    RobotSceneConfig,
    panda_urdf_path,
)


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

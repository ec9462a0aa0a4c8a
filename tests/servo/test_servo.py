import json
import math

import numpy as np
import pytest
import torch

from wbvs_lightning.geometry import sample_poses_near
from wbvs_lightning.servo.controllers import IBVSController, OracleController, make_controller
from wbvs_lightning.servo.episodes import (
    Episode,
    EpisodeError,
    generate_episodes,
    load_episodes,
    save_episodes,
)
from wbvs_lightning.servo.loop import run_episode
from wbvs_lightning.servo.metrics import add_metric, pcs
from wbvs_lightning.sim.robot import HOME_Q, PandaKinematics, PandaScene, RobotSceneConfig

SCENE = RobotSceneConfig(image_size=160)


@pytest.fixture(scope="module")
def kinematics():
    return PandaKinematics()


@pytest.fixture(scope="module")
def episodes(assets, kinematics):
    return generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 3, SCENE, kinematics
    )


def test_add_known_values():
    points = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]])
    camera = torch.eye(4)[None]
    assert add_metric(camera, camera, points).item() == 0
    shifted = camera.clone()
    shifted[0, :3, 3] = torch.tensor(
        [0.0, 0.0, 0.02]
    )  # 2 cm along the axis: every point moves 2 cm
    assert add_metric(shifted, camera, points).item() == pytest.approx(0.02)
    turned = torch.eye(4)[None]
    turned[0, :3, :3] = torch.tensor([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])  # 180 deg about z
    # |R x - x| = 2 |x| for points in the xy plane: (0 + 0.2 + 0.2) / 3
    assert add_metric(turned, camera, points).item() == pytest.approx(0.4 / 3)


def test_pcs_from_known_adds():
    add = np.array([0.01, 0.02, 0.05, np.inf])
    assert pcs(add, 0.03) == 0.5
    assert pcs(add, 0.01) == 0.0  # strictly below
    assert list(pcs(add, np.array([0.0, 0.015, 0.1]))) == [0.0, 0.25, 0.75]


def test_generated_episodes_are_reachable_wide_and_round_trip(
    episodes, kinematics, tmp_path, assets
):
    assert len(episodes) == 3
    assert all(20 <= e.baseline_deg <= 160 for e in episodes)
    for episode in episodes:
        reached = kinematics.camera_pose(torch.tensor([episode.q_target]))[0]
        assert torch.allclose(reached, torch.tensor(episode.T_world_cam_target), atol=2e-3)
    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, SCENE)
    loaded, scene = load_episodes(path, ["003_cracker_box"])
    assert loaded == episodes and scene == SCENE


def test_bad_episode_files_are_refused_before_running(episodes, tmp_path):
    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, SCENE)
    content = json.loads(path.read_text())
    with pytest.raises(EpisodeError, match="unknown object '003_cracker_box'"):
        load_episodes(path, ["035_power_drill"])
    content["episodes"][1]["T_world_cam_start"][0][0] = 5.0
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match="episode 1: T_world_cam_start has no rotation"):
        load_episodes(path, ["003_cracker_box"])
    del content["episodes"][0]["q_start"]
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match=r"missing \['q_start'\]"):
        load_episodes(path, ["003_cracker_box"])
    with pytest.raises(EpisodeError, match="not found"):
        load_episodes(tmp_path / "nowhere.json", [])


def test_oracle_reaches_every_reachable_episode(episodes, assets, kinematics):
    scene = PandaScene(assets[0], SCENE)
    results = [run_episode(e, assets[0], scene, kinematics, OracleController()) for e in episodes]
    assert pcs(np.array([r.add for r in results]), 0.03) == 1.0
    assert max(r.add for r in results) < 1e-3


def narrow_episode(kinematics, degrees: float) -> Episode:
    """The home view, and a target that pans/tilts/rolls the camera about its own centre."""
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0]
    angle = math.radians(degrees)
    generator = torch.Generator().manual_seed(0)
    candidates = sample_poses_near(start, start[:3, 3], (angle, angle), 16, generator)
    solution = kinematics.solve_camera(candidates, torch.tensor(HOME_Q).expand(16, 7))
    index = int(torch.nonzero(solution.success)[0])
    return Episode(
        0,
        "003_cracker_box",
        list(HOME_Q),
        solution.q[index].tolist(),
        start.tolist(),
        kinematics.camera_pose(solution.q[index : index + 1])[0].tolist(),
    )


def test_ibvs_converges_on_a_narrow_baseline(kinematics, assets):
    episode = narrow_episode(kinematics, 4.0)
    scene = PandaScene(assets[0], SCENE)
    result = run_episode(
        episode, assets[0], scene, kinematics, IBVSController(SCENE.K.numpy()), max_steps=20
    )
    start_add = add_metric(
        torch.tensor([episode.T_world_cam_start]),
        torch.tensor([episode.T_world_cam_target]),
        torch.from_numpy(assets[0].points) + torch.tensor([*SCENE.object_position, 0.0]),
    )
    assert float(start_add) > 0.015 and result.add < 0.3 * float(start_add)


def test_ibvs_failure_on_a_wide_baseline_is_recorded(episodes, assets, kinematics):
    wide = max(episodes, key=lambda e: e.baseline_deg)
    scene = PandaScene(assets[0], SCENE)
    result = run_episode(
        wide, assets[0], scene, kinematics, IBVSController(SCENE.K.numpy()), max_steps=5
    )
    assert result.status in {"lost_object", "ik_failed", "max_steps", "converged"}
    assert result.add > 0.03  # wide baselines defeat local feature matching


def test_controller_checks():
    with pytest.raises(ValueError, match="must be one of"):
        make_controller("pbvs")
    with pytest.raises(ValueError, match="needs --ckpt"):
        make_controller("ours")


def test_servo_run_resumes_and_reports(tmp_path, episodes):
    from wbvs_lightning.servo.report import compare_runs, read_results
    from wbvs_lightning.servo.run import run_benchmark

    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, RobotSceneConfig(image_size=48))
    out = tmp_path / "run"
    summary = run_benchmark("oracle", path, out, progress=False)
    assert summary["overall"]["episodes"] == 3 and summary["overall"]["pcs_0.03"] == 1.0
    assert {"episodes.csv", "summary.json", "table.md", "pcs.png"} <= {
        p.name for p in out.iterdir()
    }
    assert len(list((out / "trajectories").glob("*.png"))) == 3
    # an interrupted run: drop the last episode, run again, only it is redone
    lines = (out / "episodes.csv").read_text().splitlines()
    (out / "episodes.csv").write_text("\n".join(lines[:-1]) + "\n")
    run_benchmark("oracle", path, out, progress=False)
    assert sorted(r["episode_id"] for r in read_results(out / "episodes.csv")) == [0, 1, 2]
    table = compare_runs([out], tmp_path / "compare")
    assert "| overall | 1.00 | 0.000" in table and (tmp_path / "compare" / "pcs.png").is_file()
    one = episodes[0].object_id
    subset = run_benchmark("oracle", path, tmp_path / "subset", progress=False, objects=[one])
    assert list(subset["per_object"]) == [one]
    with pytest.raises(ValueError, match="no episode of the objects"):
        run_benchmark("oracle", path, tmp_path / "none", progress=False, objects=["nothing"])


def test_wrong_checkpoint_kind_is_refused(tmp_path):
    from tests.test_cli import MAIN, TINY, run_args
    from wbvs_lightning.cli import lightning_cli

    lightning_cli(["fit", "-c", MAIN, "-c", TINY, *run_args(tmp_path)])
    checkpoint = next((tmp_path / "runs").glob("*/version_0")) / "checkpoints" / "last.ckpt"
    with pytest.raises(
        ValueError, match="holds a EquivariantModule; controller rpr needs RPRModule"
    ):
        make_controller("rpr", checkpoint)
    controller = make_controller("ours", checkpoint)
    assert controller.pair.centering and controller.render.image_size == 32

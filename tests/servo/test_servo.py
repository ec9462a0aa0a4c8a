import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from wbvs_lightning.geometry import rotation_angle, sample_poses_near
from wbvs_lightning.servo.controllers import (
    Command,
    Controller,
    HybridController,
    OracleController,
    apparent_size,
    make_controller,
)
from wbvs_lightning.servo.episodes import (
    Episode,
    EpisodeError,
    check_clearance,
    load_episodes,
    save_episodes,
)
from wbvs_lightning.servo.fine import FineStage, StageChain
from wbvs_lightning.servo.loop import LoopConfig, reach, run_episode
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.servo.metrics import add_metric, cns_success, pcs, vitvs_success
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.kinematics import HOME_Q, PandaKinematics, lowest_hand_height
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig

SCENE = RobotSceneConfig(image_size=160)
ROOT = Path(__file__).resolve().parents[2]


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
    assert add_metric(shifted, camera, points).item() == pytest.approx(0.02, rel=1e-5)
    turned = torch.eye(4)[None]
    turned[0, :3, :3] = torch.tensor([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])  # 180 deg about z
    # |R x - x| = 2 |x| for points in the xy plane: (0 + 0.2 + 0.2) / 3
    assert add_metric(turned, camera, points).item() == pytest.approx(0.4 / 3, rel=1e-5)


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
    ibvs = make_controller("ibvs", K=SCENE.K.numpy())
    result = run_episode(episode, assets[0], scene, kinematics, ibvs, LoopConfig(max_steps=20))
    start_add = add_metric(
        torch.tensor([episode.T_world_cam_start]),
        torch.tensor([episode.T_world_cam_target]),
        torch.from_numpy(assets[0].points) + torch.tensor([*SCENE.object_position, 0.0]),
    )
    assert float(start_add) > 0.015 and result.add < 0.3 * float(start_add)


def test_ibvs_failure_on_a_wide_baseline_is_recorded(episodes, assets, kinematics):
    wide = max(episodes, key=lambda e: e.baseline_deg)
    scene = PandaScene(assets[0], SCENE)
    ibvs = make_controller("ibvs", K=SCENE.K.numpy())
    result = run_episode(wide, assets[0], scene, kinematics, ibvs, LoopConfig(max_steps=5))
    # wide baselines defeat local feature matching: no match survives, the object is "lost"
    # after the arm held still for every look it had
    assert result.status == "lost_object" and result.stages == "HHHHH"
    result = run_episode(wide, assets[0], scene, kinematics, ibvs, LoopConfig(hold_steps=2))
    assert result.status == "lost_object" and result.stages == "HH"
    assert result.add == pytest.approx(result.start_add, abs=1e-6) and result.add > 0.03


def test_controller_checks():
    with pytest.raises(ValueError, match="must be one of"):
        make_controller("pbvs")
    with pytest.raises(ValueError, match="needs --ckpt"):
        make_controller("ours")


def test_servo_run_resumes_and_reports(tmp_path, episodes):
    from wbvs_lightning.experiments.reports.servo import compare_runs, read_results
    from wbvs_lightning.experiments.servo_run import run_benchmark

    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, RobotSceneConfig(image_size=48))
    out = tmp_path / "run"
    summary = run_benchmark("oracle", path, out, progress=False)
    assert summary["overall"]["episodes"] == 3 and summary["overall"]["pcs_0.03"] == 1.0
    assert summary["overall"]["cns_success"] == summary["overall"]["vitvs_success"] == 1.0
    rows = read_results(out / "episodes.csv")
    assert all(0.3 < r["target_distance_m"] < 0.7 and r["start_translation_m"] > 0 for r in rows)
    assert "| CNS " in (out / "table.md").read_text()
    assert {"episodes.csv", "summary.json", "table.md", "pcs.png"} <= {
        p.name for p in out.iterdir()
    }
    assert len(list((out / "trajectories").glob("*.png"))) == 1  # one per object
    # an interrupted run: drop the last episode, run again, only it is redone
    lines = (out / "episodes.csv").read_text().splitlines()
    (out / "episodes.csv").write_text("\n".join(lines[:-1]) + "\n")
    run_benchmark("oracle", path, out, progress=False)
    assert sorted(r["episode_id"] for r in read_results(out / "episodes.csv")) == [0, 1, 2]
    table = compare_runs([out], tmp_path / "compare")
    table = " ".join(table.split())  # without the padding
    assert "| run " in table and "| 003_cracker_box |" in table
    assert (tmp_path / "compare" / "pcs.png").is_file()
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
    hybrid = make_controller("ours+vs", checkpoint, SCENE.K.numpy())
    assert isinstance(hybrid, HybridController) and hybrid.name == "ours+vs"
    assert make_controller("ours+vs", checkpoint, SCENE.K.numpy(), near_start=True).near_start
    # the learned stage reduces the 160 px camera to its training render and acts on it
    kinematics = PandaKinematics()
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].numpy()
    scene = PandaScene(load_objects(["003_cracker_box"])[0], SCENE)
    view = scene.render(np.array(HOME_Q))
    command = controller.command(view, view)
    assert command.stage == "coarse" and np.isfinite(command.T_world_cam).all()
    assert np.allclose(
        command.T_world_cam[:3, :3] @ command.T_world_cam[:3, :3].T, np.eye(3), atol=1e-4
    )
    assert np.linalg.norm(command.T_world_cam[:3, 3] - start[:3, 3]) < 0.5
    # its second opinion on an end: the turn of that command, the hybrid's the same
    turn = math.degrees(
        math.acos(np.clip((np.trace(command.T_world_cam[:3, :3] @ start[:3, :3].T) - 1) / 2, -1, 1))
    )
    assert controller.learned_turn_deg(view, view) == pytest.approx(turn, abs=1e-3)
    assert hybrid.learned_turn_deg(view, view) == pytest.approx(turn, abs=1e-3)
    # an object seen without valid depth (holes over its pixels) cannot be placed: no move
    holes = dataclasses.replace(view, depth=np.where(view.mask, 0.0, view.depth))
    assert controller.command(holes, view) is None
    assert controller.learned_turn_deg(holes, view) is None
    # the batch goes to the model's device
    controller.model.to("meta")
    assert controller._prepare(view, controller.K)["image"].device.type == "meta"


def offset_episode(kinematics, start, T_start_offset) -> Episode:
    """Target: the camera ``start``; start: ``start`` moved by ``T_start_offset``."""
    solution = kinematics.solve_camera(
        (start @ T_start_offset)[None].float(), torch.tensor([HOME_Q])
    )
    assert solution.success.item()
    return Episode(
        0,
        "003_cracker_box",
        solution.q[0].tolist(),
        list(HOME_Q),
        kinematics.camera_pose(solution.q[:1])[0].tolist(),
        start.float().tolist(),
    )


@pytest.mark.parametrize(
    "stage, twist",
    [
        ("features", [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]),  # 2 cm sideways
        ("features", [0.0, 0.0, 0.02, 0.05, 0.05, 0.05]),  # 5 deg and 2 cm along the axis
        ("photometric", [0.0, 0.0, 0.02, 0.0, 0.0, 0.0]),
        ("photometric", [0.0, 0.0, 0.0, 0.0, 0.05, 0.0]),  # 3 deg
    ],
)
def test_fine_stage_reaches_strict_success_from_a_small_offset(stage, twist, kinematics, assets):
    """Each fine stage ends within 1 cm and 1 deg of the target camera. (The photometric stage
    mistakes sideways moves for turns on an object this small, so it is not given one.)"""
    from wbvs_lightning.geometry import twist_to_transform

    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double()
    offset = twist_to_transform(torch.tensor(twist, dtype=torch.float64))
    episode = offset_episode(kinematics, start, offset)
    controller = make_controller(stage, K=SCENE.K.numpy())
    result = run_episode(episode, assets[0], PandaScene(assets[0], SCENE), kinematics, controller)
    assert result.start_add > 0.005
    assert result.status == "converged" and result.strict_success, result


class Unreachable(Controller):
    """Commands a camera 1.2 m further along the current view: beyond the arm's reach."""

    name = "unreachable"

    def command(self, current, target):
        pose = current.T_world_cam.copy()
        pose[:3, 3] += 1.2 * pose[:3, 2]
        return Command(pose, "coarse", final=False)


def test_backoff_takes_a_partial_step_where_the_full_one_is_unreachable(kinematics, assets):
    q = np.array(HOME_Q)
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double().numpy()
    goal = start.copy()
    goal[:3, 3] += 1.2 * start[:3, 2]
    assert not kinematics.solve_camera(torch.from_numpy(goal)[None].float()).success.item()
    q_reached, fraction = reach(kinematics, start, goal, q, (1.0, 0.5, 0.25, 0.125), None)
    assert fraction < 1
    reached = kinematics.camera_pose(torch.from_numpy(q_reached)[None])[0].double().numpy()
    advance = (reached[:3, 3] - start[:3, 3]) @ start[:3, 2]
    assert advance == pytest.approx(1.2 * fraction, abs=2e-3)
    # in the loop: every step backs off, none ends the episode
    episode = Episode(
        0, "003_cracker_box", list(HOME_Q), list(HOME_Q), start.tolist(), start.tolist()
    )
    result = run_episode(
        episode,
        assets[0],
        PandaScene(assets[0], RobotSceneConfig(image_size=32)),
        kinematics,
        Unreachable(),
        LoopConfig(max_steps=2),
    )
    assert result.steps >= 1 and result.backoffs >= 1 and result.status != "ik_failed"
    hopeless = reach(kinematics, start, goal, q, (1.0,), None)
    assert hopeless is None


class LookAway(Controller):
    """Turns the camera 60 deg about its own x axis (the object leaves the view) while it sees
    the object; blind otherwise."""

    name = "look_away"

    def __init__(self) -> None:
        self.returns = 0

    def command(self, current, target):
        if not current.mask.any():
            return None
        turn = np.eye(4)
        turn[1:3, 1:3] = [[0.5, -(3**0.5) / 2], [(3**0.5) / 2, 0.5]]
        return Command(current.T_world_cam @ turn, "coarse", final=False)

    def returned(self):
        self.returns += 1


def test_a_move_that_loses_the_object_is_undone_and_retried_at_half_length(kinematics, assets):
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double().numpy()
    episode = Episode(
        0, "003_cracker_box", list(HOME_Q), list(HOME_Q), start.tolist(), start.tolist()
    )
    scene = PandaScene(assets[0], RobotSceneConfig(image_size=64))
    controller = LookAway()
    result = run_episode(episode, assets[0], scene, kinematics, controller, LoopConfig(max_steps=5))
    views = result.views[1:]  # the start, then one view per step
    assert result.stages == "CRCCR" and controller.returns == 2
    turned = [
        math.degrees(
            float(rotation_angle(torch.from_numpy(start[:3, :3].T @ v.T_world_cam[:3, :3])))
        )
        for v in views
    ]
    # 60 deg (lost), back to the start, 30 deg (in view), a full 60 deg more (lost), back
    assert turned == pytest.approx([0, 60, 0, 30, 90, 30], abs=0.5)
    assert [bool(v.mask.any()) for v in views] == [True, False, True, True, False, True]
    assert np.allclose(views[2].T_world_cam, views[0].T_world_cam, atol=1e-4)
    assert np.allclose(views[5].T_world_cam, views[3].T_world_cam, atol=1e-4)
    # without returns the arm holds still where it lost the object
    held = run_episode(
        episode, assets[0], scene, kinematics, LookAway(), LoopConfig(returns=0, max_steps=3)
    )
    assert held.stages == "CHH"
    with pytest.raises(ValueError, match="returns"):
        LoopConfig(returns=-1)


class SlabWorkspace:
    """A stand-in for the arm whose "joints" are the camera pose itself (16 numbers), reachable
    where the camera lies inside the unit ball and within 0.1 of the plane y = 0; local IK
    stops at the nearest reachable position."""

    retries = 4

    @staticmethod
    def reachable(pose: np.ndarray) -> bool:
        return bool(np.linalg.norm(pose[:3, 3]) < 1 and abs(pose[1, 3]) < 0.1)

    def solve_camera_local(self, T_base_cam, q_seed):
        pose = np.array(T_base_cam, dtype=np.float64)
        reached = self.reachable(pose)
        pose[1, 3] = np.clip(pose[1, 3], -0.0999, 0.0999)
        pose[:3, 3] *= min(1.0, 0.9999 / np.linalg.norm(pose[:3, 3]))
        return pose.reshape(-1), reached

    def solve_camera_restarting(self, T_base_cam, q_seed, retries=None):
        poses = np.asarray(T_base_cam, dtype=np.float64)
        return poses.reshape(len(poses), -1), np.array([self.reachable(p) for p in poses])

    def camera_pose(self, q):
        return np.asarray(q, dtype=np.float64).reshape(4, 4)


def pose_at(x: float, y: float = 0.0, turn_deg: float = 0.0) -> np.ndarray:
    from wbvs_lightning.geometry import axis_angle_to_matrix

    pose = np.eye(4)
    pose[:3, :3] = axis_angle_to_matrix(torch.tensor([0, 0, math.radians(turn_deg)])).numpy()
    pose[:3, 3] = [x, y, 0.0]
    return pose


def test_backoff_follows_the_geodesic_where_the_screw_motion_swings_out_of_reach():
    arm, ladder = SlabWorkspace(), (1.0, 0.5, 0.25)
    start, goal = pose_at(0.0), pose_at(1.5, turn_deg=170)  # the goal is out of the ball
    found = reach(arm, start, goal, start.reshape(-1), ladder, None)
    assert found is not None
    q, fraction = found
    # the screw motion's half-way point arcs off the line, out of the slab; the geodesic's does not
    from wbvs_lightning.geometry import transform_interpolate

    half = torch.tensor(0.5, dtype=torch.float64)
    arc = transform_interpolate(*(torch.from_numpy(p) for p in (start, goal)), half).numpy()
    assert abs(arc[1, 3]) > 0.5
    assert fraction == 0.5
    assert np.allclose(q.reshape(4, 4)[:3, 3], [0.75, 0, 0], atol=1e-9)
    # a goal reached straight away needs no back-off
    q, fraction = reach(arm, start, pose_at(0.5, turn_deg=30), start.reshape(-1), ladder, None)
    assert fraction == 1.0 and np.allclose(q.reshape(4, 4), pose_at(0.5, turn_deg=30))


def looking_down_at(x: float, height_m: float) -> np.ndarray:
    pose = np.diag([1.0, -1.0, -1.0, 1.0])  # the camera's z axis points down
    pose[:3, 3] = [x, 0.0, height_m]
    return pose


def test_no_move_takes_the_hand_into_the_table():
    arm, ladder = SlabWorkspace(), (1.0, 0.5, 0.25)
    start = looking_down_at(0.0, 0.4)
    goal = looking_down_at(0.0, -0.1)  # the camera 10 cm under the table top
    assert reach(arm, start, goal, start.reshape(-1), ladder, None)[1] == 1.0  # no check
    q, fraction = reach(arm, start, goal, start.reshape(-1), ladder, None, clearance_m=0.03)
    # half way, the camera is at 15 cm and the fingertips 8.34 cm below it: clear
    assert fraction == 0.5 and lowest_hand_height(arm.camera_pose(q)) >= 0.03
    # with no clear fraction, the command raised until the fingertips are 3 cm above the table
    q, fraction = reach(arm, start, goal, start.reshape(-1), (1.0,), None, clearance_m=0.03)
    reached = arm.camera_pose(q)
    assert reached[2, 3] == pytest.approx(0.03 + 0.1034 - 0.02, abs=1e-9)
    assert np.allclose(reached[:3, :3], goal[:3, :3])
    assert fraction == pytest.approx(1 - (reached[2, 3] + 0.1) / 0.5, abs=1e-9)
    # a command beside the start and under the table: the hand only rises to the clearance
    low = looking_down_at(0.0, 0.1)
    q, fraction = reach(arm, low, goal, low.reshape(-1), (1.0,), 0.2, clearance_m=0.03)
    assert fraction == 0.0 and lowest_hand_height(arm.camera_pose(q)) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="table_clearance_m"):
        LoopConfig(table_clearance_m=-0.01)


class Dive(Controller):
    """Commands the camera 0.6 m straight down, through the table top."""

    name = "dive"

    def command(self, current, target):
        pose = current.T_world_cam.astype(np.float64).copy()
        pose[2, 3] -= 0.6
        return Command(pose, "coarse", final=False)


def test_the_loop_keeps_the_hand_above_the_table(kinematics, assets):
    start = kinematics.camera_pose(np.array(HOME_Q))
    episode = Episode(
        0, "003_cracker_box", list(HOME_Q), list(HOME_Q), start.tolist(), start.tolist()
    )
    scene = PandaScene(assets[0], RobotSceneConfig(image_size=32))
    result = run_episode(episode, assets[0], scene, kinematics, Dive(), LoopConfig(max_steps=3))
    heights = lowest_hand_height(np.stack([view.T_world_cam for view in result.views[1:]]))
    assert result.steps >= 1 and result.backoffs >= 1
    assert heights.min() >= 0.03 - 2e-3  # IK's position tolerance
    assert heights.min() < 0.2  # it did go down


def test_an_episode_whose_target_is_under_the_clearance_is_refused():
    low = looking_down_at(0.5, 0.12).tolist()  # the fingertips 3.66 cm above the table top
    high = looking_down_at(0.5, 0.4).tolist()
    episode = Episode(3, "003_cracker_box", list(HOME_Q), list(HOME_Q), high, low)
    check_clearance([episode], None)
    check_clearance([episode], 0.03)
    with pytest.raises(EpisodeError, match=r"episode 3: T_world_cam_target .* 3\.7 cm"):
        check_clearance([episode], 0.05)


def test_a_move_with_no_reachable_fraction_goes_to_the_nearest_reachable_pose():
    arm, start = SlabWorkspace(), pose_at(0.5)
    goal = pose_at(2.5)  # 2 m ahead: every fraction of (1.0,) is out of the ball
    assert reach(arm, start, goal, start.reshape(-1), (1.0,), None) is None
    q, progress = reach(arm, start, goal, start.reshape(-1), (1.0,), 0.2)
    assert np.allclose(q.reshape(4, 4)[:3, 3], [0.9999, 0, 0], atol=1e-9)
    assert progress == pytest.approx(1 - 1.5001 / 2.0, abs=1e-6)
    # from the boundary, outwards: the nearest reachable pose closes too little
    edge = pose_at(0.99)
    assert reach(arm, edge, pose_at(2.0), edge.reshape(-1), (1.0,), 0.2) is None
    with pytest.raises(ValueError, match="min_progress"):
        LoopConfig(min_progress=1.5)


def test_episode_files_with_duplicate_ids_or_unknown_scene_keys_are_refused(episodes, tmp_path):
    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, SCENE)
    content = json.loads(path.read_text())
    content["scene"]["exposure"] = 2
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match=r"unknown scene key\(s\) \['exposure'\]"):
        load_episodes(path, ["003_cracker_box"])
    del content["scene"]["exposure"]
    content["episodes"][2]["id"] = content["episodes"][0]["id"]
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match="episode 0: the id is used twice"):
        load_episodes(path, ["003_cracker_box"])


def test_servo_folder_refuses_another_identity_and_resumes_a_truncated_csv(tmp_path, episodes):
    from wbvs_lightning.experiments.reports.servo import read_results
    from wbvs_lightning.experiments.servo_run import ServoRunError, run_benchmark

    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, RobotSceneConfig(image_size=48))
    out = tmp_path / "run"
    run_benchmark("oracle", path, out, progress=False)
    identity = json.loads((out / "identity.json").read_text())
    assert identity["controller"] == "oracle" and len(identity["episodes_sha256"]) == 64
    with pytest.raises(ServoRunError, match=r"holds another run \(loop: "):
        run_benchmark("oracle", path, out, loop=LoopConfig(max_steps=3), progress=False)
    with pytest.raises(ServoRunError, match=r"holds another run \(camera: "):
        run_benchmark("oracle", path, out, wrist_image_size=64, progress=False)
    # a killed run: the last row half written
    text = (out / "episodes.csv").read_text()
    (out / "episodes.csv").write_text(text[: text.rindex("\n", 0, len(text) - 1) + 12])
    assert len(read_results(out / "episodes.csv")) == 2
    summary = run_benchmark("oracle", path, out, progress=False)
    assert summary["overall"]["episodes"] == 3
    assert sorted(r["episode_id"] for r in read_results(out / "episodes.csv")) == [0, 1, 2]


def test_servo_print_config_is_a_config_that_reruns_the_same_identity(tmp_path, episodes, capsys):
    from wbvs_lightning.cli import main
    from wbvs_lightning.experiments.reports.servo import read_results

    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, RobotSceneConfig(image_size=48))
    out = tmp_path / "run"
    options = ["servo", "--controller", "oracle", "--episodes", str(path), "--out", str(out)]
    with pytest.raises(SystemExit) as exit_info:
        main([*options, "--loop.max-steps", "4", "--print_config"])
    assert exit_info.value.code == 0
    config = tmp_path / "servo.yaml"
    config.write_text(capsys.readouterr().out)
    assert yaml.safe_load(config.read_text())["loop"]["max_steps"] == 4
    main(["servo", "--config", str(config)])
    identity = (out / "identity.json").read_text()
    assert json.loads(identity)["loop"]["max_steps"] == 4
    main(["servo", "--config", str(config)])  # the same identity: resumes, nothing doubled
    assert (out / "identity.json").read_text() == identity
    assert sorted(r["episode_id"] for r in read_results(out / "episodes.csv")) == [0, 1, 2]


def test_default_servo_folder_names_the_checkpoints_run():
    from wbvs_lightning.experiments.servo_run import default_out

    first = default_out("ours", "ycb6.json", "runs/group/version_0/checkpoints/best.ckpt")
    second = default_out("ours", "ycb6.json", "runs/default_group/version_0/checkpoints/best.ckpt")
    assert first != second and first.name == "ours_group-version_0-best_ycb6"
    assert default_out("oracle", "ycb6.json").name == "oracle_ycb6"


def test_summary_reports_every_metric(tmp_path, episodes):
    from wbvs_lightning.experiments.servo_run import run_benchmark

    path = tmp_path / "episodes.json"
    save_episodes(path, episodes, RobotSceneConfig(image_size=48))
    summary = run_benchmark("oracle", path, tmp_path / "run", progress=False)
    overall = summary["overall"]
    for key in ("pcs_0.01", "pcs_0.03", "pcs_0.05", "strict_success", "add_s_mean", "backoffs"):
        assert key in overall
    assert overall["strict_success"] == 1.0 and overall["add_s_mean"] <= overall["add_mean"] + 1e-9
    assert overall["render_ms"] > 0 and overall["ik_ms"] > 0 and overall["loop_hz"] > 0
    bands = summary["per_band_deg"]
    assert sum(block["episodes"] for block in bands.values()) == 3
    table = (tmp_path / "run" / "table.md").read_text()
    assert "initial rotation (deg)" in table and "Time per step (ms)" in table


def test_apparent_size_is_the_same_from_twice_as_far_and_counts_only_valid_depth():
    from wbvs_lightning.recipe import View

    def view(side: int, depth: float) -> View:
        mask = np.zeros((64, 64), bool)
        mask[:side, :side] = True
        return View(np.zeros((64, 64, 3), np.uint8), mask, np.where(mask, depth, 0.0), np.eye(4))

    near, far = view(32, 0.3), view(16, 0.6)  # a quarter of the pixels at twice the distance
    assert apparent_size(near) == pytest.approx(0.25 * 0.09, rel=1e-6)
    assert apparent_size(far) == pytest.approx(apparent_size(near), rel=1e-6)
    holes = dataclasses.replace(near, depth=np.zeros((64, 64), np.float32))
    assert apparent_size(holes) is None


class ScriptedCoarse(Controller):
    """A coarse stage whose commanded moves shrink by the scripted rotations (deg) about z."""

    name = "scripted"

    def __init__(self, degrees: list[float]) -> None:
        self.degrees = list(degrees)

    def command(self, current, target):
        pose = current.T_world_cam.astype(np.float64).copy()
        turn = math.radians(self.degrees.pop(0))
        pose[:3, :3] = pose[:3, :3] @ np.array(
            [[math.cos(turn), -math.sin(turn), 0], [math.sin(turn), math.cos(turn), 0], [0, 0, 1]]
        )
        return Command(pose, "coarse")


class ScriptedFine(FineStage):
    """A fine stage that sees (answers the target pose) only on the scripted looks."""

    name = "scripted_fine"

    def __init__(self, sees: list[bool], local: bool = False) -> None:
        self.sees, self.local = list(sees), local

    def next_camera_pose(self, current, target):
        return target.T_world_cam if self.sees.pop(0) else None


def test_hybrid_hands_over_on_a_small_or_stalled_move_and_falls_back_when_blind():
    from wbvs_lightning.recipe import View

    blank = np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool), np.ones((4, 4), np.float32)
    current, target = (
        View(*blank, np.eye(4, dtype=np.float32)),
        View(*blank, np.eye(4, dtype=np.float32)),
    )
    # moves of 40, 20 deg: coarse; 5 deg: hand over, the fine stage sees; then it is blind once
    hybrid = HybridController(ScriptedCoarse([40, 20, 5, 3]), ScriptedFine([True, False, True]))
    hybrid.reset()
    stages = [hybrid.command(current, target) for _ in range(5)]
    assert [(c.stage, c.final) for c in stages[:5]] == [
        ("coarse", False),
        ("coarse", False),
        ("fine", True),
        ("coarse", False),  # the fall-back: one coarse step
        ("fine", True),
    ]
    # after the hand-over, a blind look with a far coarse move (25 deg) holds still instead
    far = HybridController(ScriptedCoarse([5, 25]), ScriptedFine([True, False]))
    far.reset()
    assert far.command(current, target).stage == "fine" and far.command(current, target) is None
    # a coarse move that stops shrinking (30 after 20 deg) also hands over
    stalled = HybridController(ScriptedCoarse([20, 30]), ScriptedFine([True]))
    stalled.reset()
    assert [stalled.command(current, target).stage for _ in range(2)] == ["coarse", "fine"]


def test_a_local_fine_stage_waits_for_the_coarse_stage_to_come_near_after_a_far_stall():
    from wbvs_lightning.recipe import View

    blank = np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool), np.ones((4, 4), np.float32)
    current, target = (View(*blank, np.eye(4, dtype=np.float32)) for _ in range(2))
    # 30 after 20 deg stalls (a hand-over), but 30 and 25 deg are beyond the fall-back limit
    # (20 deg): the photometric-like stage may not act yet, the coarse stage leads; at 5 deg it
    # acts, the camera is located, and from then on it acts without asking the coarse stage
    coarse = ScriptedCoarse([20, 30, 25, 5])
    hybrid = HybridController(coarse, ScriptedFine([True] * 5, local=True))
    hybrid.reset()
    stages = [hybrid.command(current, target).stage for _ in range(5)]
    assert stages == ["coarse", "coarse", "coarse", "fine", "fine"] and not coarse.degrees
    # not located, a blind look follows even a far coarse step (a located one holds still)
    blind = HybridController(ScriptedCoarse([20, 30, 90]), ScriptedFine([False, False]))
    blind.reset()
    assert [blind.command(current, target).stage for _ in range(3)] == ["coarse"] * 3
    # an evidence-based stage acts as soon as it is handed over, far or near
    evidence = HybridController(ScriptedCoarse([20, 30]), ScriptedFine([True]))
    evidence.reset()
    assert [evidence.command(current, target).stage for _ in range(2)] == ["coarse", "fine"]
    # a chain is local when the stage that acted is
    chain = StageChain(ScriptedFine([False, True]), ScriptedFine([True], local=True))
    chain.next_camera_pose(current, target)
    assert chain.local
    chain.next_camera_pose(current, target)
    assert not chain.local


def test_an_unreachable_coarse_command_hands_over_to_the_fine_stage():
    from wbvs_lightning.recipe import View

    blank = np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool), np.ones((4, 4), np.float32)
    current, target = (View(*blank, np.eye(4, dtype=np.float32)) for _ in range(2))
    hybrid = HybridController(ScriptedCoarse([40]), ScriptedFine([True]))
    hybrid.reset()
    assert hybrid.command(current, target).stage == "coarse"
    retry = hybrid.unreachable(current, target)
    assert retry.stage == "fine" and retry.final
    assert hybrid.unreachable(current, target) is None  # a fine command has no fall-back
    assert OracleController().unreachable(current, target) is None


def test_a_move_the_loop_undid_hands_over_to_the_fine_stage():
    """The loop undoes a move that lost the object: the coarse estimate behind it was wrong,
    so the fine stage acts from the look back where it started, at the camera's resolution."""
    from wbvs_lightning.recipe import View

    blank = np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool), np.ones((4, 4), np.float32)
    current, target = (View(*blank, np.eye(4, dtype=np.float32)) for _ in range(2))

    class Sized(ScriptedCoarse):
        def look_size(self):
            return 2

    hybrid = HybridController(Sized([40, 40]), ScriptedFine([True]))
    hybrid.reset()
    assert hybrid.command(current, target).stage == "coarse" and hybrid.look_size() == 2
    hybrid.returned()
    assert hybrid.look_size() is None
    assert hybrid.command(current, target).stage == "fine"


def test_servo_tool_errors_are_one_line_with_exit_status_2(tmp_path, capsys):
    from wbvs_lightning.cli import main

    cases = [
        (["--controller", "ours"], "controller ours needs --ckpt"),
        (["--controller", "oracle", "--episodes", str(tmp_path / "none.json")], "not found"),
        (["--controller", "oracle", "--loop.max_steps", "0"], "max_steps=0 must be >= 1"),
    ]
    for arguments, message in cases:
        with pytest.raises(SystemExit) as stopped:
            main(["servo", *arguments, "--out", str(tmp_path / "out")])
        error = capsys.readouterr().err.strip()
        assert stopped.value.code == 2 and error.startswith("error: ") and message in error
        assert len(error.splitlines()) == 1


def test_make_episodes_never_replaces_a_file_unless_asked(tmp_path, capsys):
    from wbvs_lightning.cli import main

    existing = tmp_path / "ycb6.json"
    existing.write_text("{}")
    with pytest.raises(SystemExit) as stopped:
        main(["make-episodes", "--out", str(existing)])
    assert stopped.value.code == 2 and "--overwrite" in capsys.readouterr().err
    assert existing.read_text() == "{}"


@pytest.mark.slow
def test_the_batch_that_once_broke_the_solver_makes_episodes():
    """Issue 13's batch: pytorch-kinematics' solve once raised 'the input matrix is singular'
    here; a breakdown is now a per-pose failure, so generation finishes."""
    from wbvs_lightning.data.datamodule import DEFAULT_OBJECTS
    from wbvs_lightning.servo.making import generate_episodes

    assets = load_objects(DEFAULT_OBJECTS)
    centers = {asset.object_id: asset.center for asset in assets}
    episodes = generate_episodes(
        DEFAULT_OBJECTS,
        centers,
        4,
        RobotSceneConfig(),
        PandaKinematics(),
        seed=777,
        baseline_deg=(4, 12),
        candidates=512,
    )
    assert len(episodes) == 24 and {e.object_id for e in episodes} == set(DEFAULT_OBJECTS)
    assert all(4 <= e.baseline_deg <= 12 for e in episodes)


def test_a_custom_mesh_gets_episodes_and_is_servoed(tmp_path, capsys):
    """A textured trimesh box saved as .glb: make-episodes, then the servo benchmark on it."""
    from tests.meshes import textured_box
    from wbvs_lightning.cli import main
    from wbvs_lightning.experiments.servo_run import run_benchmark

    mesh = textured_box(tmp_path / "meshes" / "my_box.glb")
    path = tmp_path / "box_episodes.json"
    main(["make-episodes", "--out", str(path), "--objects", str(mesh), "--per-object", "2"])
    episodes, _ = load_episodes(path, None)
    assert [e.object_id for e in episodes] == [str(mesh.resolve())] * 2
    summary = run_benchmark(
        "oracle",
        path,
        tmp_path / "servo",
        asset_root="/nowhere",
        wrist_image_size=64,
        progress=False,
    )
    assert summary["overall"]["episodes"] == 2 and summary["overall"]["pcs_0.01"] == 1.0
    assert (tmp_path / "servo" / "trajectories" / "episode_000.png").is_file()


@pytest.mark.slow
def test_two_runs_into_one_folder_one_refuses_and_ctrl_c_keeps_every_row(tmp_path, episodes):
    """A second servo run into a folder that a run is writing stops with one line naming it;
    Ctrl-C ends the first with one line and status 130, every finished row kept; a rerun
    completes the file with each episode once."""
    import dataclasses
    import os
    import signal
    import subprocess
    import sys
    import time

    from wbvs_lightning.experiments.reports.servo import read_results
    from wbvs_lightning.experiments.servo_run import run_benchmark

    many = [dataclasses.replace(e, id=10 * copy + e.id) for copy in range(60) for e in episodes]
    path = tmp_path / "episodes.json"
    save_episodes(path, many, RobotSceneConfig(image_size=96))
    out = tmp_path / "run"
    command = [sys.executable, "-m", "wbvs_lightning", "servo", "--controller", "oracle"]
    command += ["--episodes", str(path), "--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def wait_for(condition, what: str) -> None:
        deadline = time.monotonic() + 120
        while not condition():
            assert first.poll() is None and time.monotonic() < deadline, what
            time.sleep(0.2)

    def interruptible() -> None:  # a shell's background job inherits SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    first = subprocess.Popen(
        command, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT, preexec_fn=interruptible
    )
    lock = out / ".lock"
    wait_for(lambda: lock.is_file() and lock.read_text() == str(first.pid), "the first's lock")
    first.send_signal(signal.SIGSTOP)  # held mid-run, however fast this machine is
    second = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT)
    first.send_signal(signal.SIGCONT)
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"error: the servo folder {out} is in use by process {first.pid}: wait for it to "
        "finish, or pass another --out"
    ]
    wait_for(lambda: len(read_results(out / "episodes.csv")) >= 2, "two finished episodes")
    first.send_signal(signal.SIGSTOP)
    first.send_signal(signal.SIGINT)
    first.send_signal(signal.SIGCONT)
    _, stderr = first.communicate(timeout=60)
    assert first.returncode == 130
    assert stderr.strip().splitlines()[-1].startswith("interrupted: every finished episode is kept")
    kept = [row["episode_id"] for row in read_results(out / "episodes.csv")]
    assert 2 <= len(kept) < len(many) and len(set(kept)) == len(kept)
    summary = run_benchmark("oracle", path, out, progress=False)
    assert summary["overall"]["episodes"] == len(many)
    ids = [row["episode_id"] for row in read_results(out / "episodes.csv")]
    assert sorted(ids) == sorted(e.id for e in many)


def test_generated_episodes_never_repeat_a_start_target_pair(assets, kinematics):
    """Asked for more episodes than distinct pairs of its few candidates, generation refuses;
    what it makes holds each pair once."""
    centers = {"003_cracker_box": assets[0].center}
    made = generate_episodes(["003_cracker_box"], centers, 12, SCENE, kinematics, candidates=24)
    pairs = [(json.dumps(e.T_world_cam_start), json.dumps(e.T_world_cam_target)) for e in made]
    assert len(set(pairs)) == len(pairs) == 12
    with pytest.raises(EpisodeError, match="distinct episodes"):
        generate_episodes(["003_cracker_box"], centers, 200, SCENE, kinematics, candidates=8)


def test_cns_and_vitvs_success_on_hand_computed_cases():
    # CNS: translation under 10 % of the target camera's distance, rotation under 10 deg
    assert cns_success(0.049, 9.9, 0.5)
    assert not cns_success(0.05, 5.0, 0.5) and not cns_success(0.01, 10.0, 0.5)
    assert cns_success(0.08, 1.0, 0.9) and not cns_success(0.08, 1.0, 0.7)
    # ViT-VS: both errors cut to a tenth of the start's, or strict (1 cm and 1 deg)
    assert vitvs_success(0.02, 6.0, 0.2, 60.0)
    assert not vitvs_success(0.021, 6.0, 0.2, 60.0) and not vitvs_success(0.02, 6.1, 0.2, 60.0)
    assert vitvs_success(0.009, 0.9, 0.05, 5.0)  # not cut by 90 %, but strict
    assert not vitvs_success(0.011, 0.4, 0.05, 5.0)


class ReducedCoarse(ScriptedCoarse):
    """A scripted coarse stage that reads images of ``size`` px, as a learned one reads its
    training renders' size."""

    def __init__(self, degrees: list[float], size: int) -> None:
        super().__init__(degrees)
        self.size, self.sizes = size, []

    def command(self, current, target):
        self.sizes.append(current.rgb.shape[0])
        return super().command(current, target)

    def look_size(self):
        return self.size

    def set_intrinsics(self, K):
        pass


def test_a_reduced_coarse_look_hands_over_with_a_coarse_move_and_the_fine_stage_sees_full_images():
    from wbvs_lightning.recipe import View

    def view(size):
        blank = np.zeros((size, size, 3), np.uint8), np.ones((size, size), bool)
        return View(*blank, np.ones((size, size), np.float32), np.eye(4, dtype=np.float32))

    reduced, full = view(2), view(4)
    fine = ScriptedFine([True])
    hybrid = HybridController(ReducedCoarse([40, 5], size=2), fine)
    hybrid.reset()
    assert hybrid.look_size() == 2
    assert hybrid.command(reduced, full).stage == "coarse"
    # the hand-over on a reduced look: its coarse move, the fine stage not asked (it reads
    # full images), and full images from now on
    handed = hybrid.command(reduced, full)
    assert (handed.stage, handed.final) == ("coarse", False) and fine.sees == [True]
    assert hybrid.look_size() is None
    # the hand-over's coarse move proving unreachable: stay, and let the fine stage act next
    stay = hybrid.unreachable(reduced, full)
    assert np.array_equal(stay.T_world_cam, reduced.T_world_cam) and not stay.final
    assert hybrid.command(full, full).stage == "fine"
    # an unreachable command on a reduced look: stay, and look again with the full image
    unreachable = HybridController(ReducedCoarse([40], size=2), ScriptedFine([True]))
    unreachable.reset()
    unreachable.command(reduced, full)
    stay = unreachable.unreachable(reduced, full)
    assert np.array_equal(stay.T_world_cam, reduced.T_world_cam) and not stay.final
    assert unreachable.look_size() is None


def test_a_start_the_fine_stage_finds_near_is_handed_over_at_once_on_a_full_look():
    """``near_start``: the first look, taken in full, goes to the fine stage first; its move
    is taken (located) where it acts on evidence and is within twice the hand-over
    thresholds. A far or ``local`` answer, or a reduced look, leaves the coarse stage leading,
    the fine stage reset. Off, the first look is the coarse stage's."""
    from wbvs_lightning.recipe import View

    def view(size, turn_deg=0.0):
        pose = np.eye(4, dtype=np.float32)
        turn = math.radians(turn_deg)
        pose[:2, :2] = [[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]]
        blank = np.zeros((size, size, 3), np.uint8), np.ones((size, size), bool)
        return View(*blank, np.ones((size, size), np.float32), pose)

    class Counted(ScriptedFine):
        resets = 0

        def reset(self):
            self.resets += 1

    near_target, far_target, current = view(4, 15), view(4, 30), view(4)
    coarse = ReducedCoarse([90], size=2)
    hybrid = HybridController(coarse, ScriptedFine([True, True]), near_start=True)
    hybrid.reset()
    assert hybrid.look_size() is None  # the first look in full
    first = hybrid.command(current, near_target)
    assert first.stage == "fine" and np.allclose(first.T_world_cam, near_target.T_world_cam)
    assert hybrid.located and coarse.degrees == [90]  # the learned stage not asked
    assert hybrid.look_size() is None and hybrid.command(current, near_target).stage == "fine"
    # the fine stage's move 30 deg, three times the 10-deg threshold: the coarse stage leads
    fine = Counted([True, True])
    far = HybridController(ReducedCoarse([90, 40], size=2), fine, near_start=True)
    far.reset()
    resets = fine.resets
    assert far.command(current, far_target).stage == "coarse" and fine.resets == resets + 1
    assert far.look_size() == 2 and not far.located and fine.sees == [True]
    # a local stage (a linearisation) is no evidence of where the target is
    fine = ScriptedFine([True], local=True)
    local = HybridController(ReducedCoarse([90], size=2), fine, near_start=True)
    local.reset()
    assert local.command(current, near_target).stage == "coarse"
    # a reduced first look (the camera's low-resolution mode): not shown to the fine stage
    reduced = HybridController(ReducedCoarse([90], size=2), ScriptedFine([True]), near_start=True)
    reduced.reset()
    assert reduced.command(view(2), near_target).stage == "coarse"
    # off (the default): the coarse stage reads the first look, at its own size
    off = HybridController(ReducedCoarse([90], size=2), ScriptedFine([True]))
    off.reset()
    assert off.look_size() == 2 and off.command(current, near_target).stage == "coarse"


def test_view_intrinsics_scale_with_the_image_size():
    from wbvs_lightning.recipe import View
    from wbvs_lightning.servo.controllers import view_intrinsics

    def view(size):
        return View(np.zeros((size, size, 3), np.uint8), None, None, np.eye(4))

    K = np.array([[400.0, 0, 190], [0, 410.0, 194], [0, 0, 1]])
    scaled = view_intrinsics(K, view(256), view(384))
    assert np.allclose(
        scaled, [[400 * 2 / 3, 0, 190 * 2 / 3], [0, 410 * 2 / 3, 194 * 2 / 3], [0, 0, 1]]
    )
    assert (
        view_intrinsics(K, view(384), view(384)) is K
        and view_intrinsics(None, view(8), view(4)) is None
    )


def test_the_loop_renders_coarse_looks_at_the_stage_size_and_the_fine_ones_in_full(
    kinematics, assets
):
    start = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double().numpy()
    episode = Episode(
        0, "003_cracker_box", list(HOME_Q), list(HOME_Q), start.tolist(), start.tolist()
    )
    scene = PandaScene(assets[0], RobotSceneConfig(image_size=64))
    coarse = ReducedCoarse([20, 5], size=32)
    hybrid = HybridController(coarse, ScriptedFine([True, True]))
    result = run_episode(episode, assets[0], scene, kinematics, hybrid, LoopConfig(max_steps=4))
    sizes = [v.rgb.shape[0] for v in result.views]
    # target, start (reduced), after the first coarse move (reduced), after the hand-over's
    # coarse move (full), after each fine move (full): the second is small, converged
    assert result.stages == "CCFF" and result.status == "converged"
    assert sizes == [64, 32, 32, 64, 64, 64] and coarse.sizes == [32, 32]
    # the reduced look is the same camera: the object covers the same share of the image
    full = scene.render(np.array(HOME_Q), 0)
    small = scene.render(np.array(HOME_Q), 0, image_size=32)
    assert small.mask.mean() == pytest.approx(full.mask.mean(), abs=0.02)
    assert np.array_equal(small.T_world_cam, full.T_world_cam)
    # without reduced looks every image is the camera's
    plain = run_episode(
        episode,
        assets[0],
        scene,
        kinematics,
        HybridController(ReducedCoarse([20, 5], size=32), ScriptedFine([True] * 3)),
        LoopConfig(max_steps=4, reduced_looks=False),
    )
    assert {v.rgb.shape[0] for v in plain.views} == {64}

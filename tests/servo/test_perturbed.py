"""The servo benchmark in a perturbed world: episodes format 2, make-episodes --perturb, the
CNS protocol, the loop's staging and the report by perturbation kind."""

import json
import math

import numpy as np
import pytest
import torch

from tests.servo.conftest import SCENE
from wbvs_lightning.cli import main
from wbvs_lightning.experiments.reports.servo import by_perturbation
from wbvs_lightning.geometry import geodesic_angle, sample_tabletop_poses
from wbvs_lightning.perturbations import IntrinsicsError, Perturbation
from wbvs_lightning.servo.controllers import OracleController
from wbvs_lightning.servo.episodes import FORMAT, FORMAT_V1, EpisodeError, load_episodes
from wbvs_lightning.servo.fine import FeatureStage, FineStage, StageChain
from wbvs_lightning.servo.loop import run_episode
from wbvs_lightning.servo.making import kind_sets, wanted_baselines
from wbvs_lightning.sim.kinematics import HOME_Q, PandaKinematics
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig


def make(out, *args):
    main(["make-episodes", "--out", str(out), *args])


def test_make_episodes_perturb_is_seeded_keeps_the_poses_and_records_each_kind(
    tmp_path, base_file, capsys
):
    kinds = "light,distractors,occluder,noise,intrinsics"
    for name in ("a", "b"):
        make(tmp_path / f"{name}.json", "--base", str(base_file), "--perturb", kinds)
    make(tmp_path / "c.json", "--base", str(base_file), "--perturb", kinds, "--seed", "1")
    a, b, c = ((tmp_path / f"{n}.json").read_text() for n in "abc")
    assert a == b and a != c
    content = json.loads(a)
    assert content["format"] == FORMAT and json.loads(base_file.read_text())["format"] == FORMAT_V1
    perturbed, _ = load_episodes(tmp_path / "a.json", None)
    plain, _ = load_episodes(base_file, None)
    assert [e.kinds for e in perturbed] == ["light", "distractors"]
    for before, after in zip(plain, perturbed, strict=True):
        assert (
            after.T_world_cam_start == before.T_world_cam_start
            and after.q_target == before.q_target
        )
    assert 2 <= len(perturbed[1].perturbation.distractors) <= 5
    assert content["episodes"][0]["perturbation"]["kinds"] == ["light"]


def test_kind_sets_are_each_kind_alone_then_all():
    assert kind_sets(("noise", "light")) == [("light",), ("noise",), ("light", "noise")]
    assert kind_sets(("occluder",)) == [("occluder",)]
    assert kind_sets(()) == []


def test_a_perturbation_in_a_format_1_file_or_an_unknown_kind_is_refused(tmp_path, base_file):
    content = json.loads(base_file.read_text())
    content["episodes"][0]["perturbation"] = Perturbation(
        3, intrinsics=IntrinsicsError((1.02, 0.98), (0.0, 0.0))
    ).to_json()
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match="a perturbation needs 'format'"):
        load_episodes(path, None)
    content["format"] = FORMAT
    content["episodes"][0]["perturbation"]["distractors"] = [
        {"object_id": "999_nothing", "position": [0.7, 0.1], "yaw": 0.0}
    ]
    content["episodes"][0]["perturbation"]["kinds"] = ["distractors", "intrinsics"]
    path.write_text(json.dumps(content))
    with pytest.raises(EpisodeError, match=r"unknown distractor\(s\) \['999_nothing'\]"):
        load_episodes(path, ["003_cracker_box"])
    with pytest.raises(SystemExit):
        make(tmp_path / "x.json", "--base", str(base_file), "--perturb", "light,fog")


def test_cns_poses_lie_on_the_sphere_look_at_the_centre_and_keep_the_roll():
    center = torch.tensor([0.4, 0.0, 0.07])
    poses = sample_tabletop_poses(
        500,
        center,
        (0.5, 0.9),
        (math.radians(70), math.radians(90)),
        (math.radians(-15), math.radians(15)),
        torch.Generator().manual_seed(0),
    )
    offset = poses[:, :3, 3] - center
    radius = offset.norm(dim=-1)
    assert radius.min() >= 0.5 - 1e-5 and radius.max() <= 0.9 + 1e-5
    elevation = torch.rad2deg(torch.asin(offset[:, 2] / radius))
    assert elevation.min() >= 70 - 1e-3 and elevation.max() <= 90 + 1e-3
    forward = poses[:, :3, 2]
    assert torch.allclose(forward, -offset / radius[:, None], atol=1e-5)  # looks at the centre
    angles = torch.rad2deg(geodesic_angle(poses[:1, :3, :3].expand(500, 3, 3), poses[:, :3, :3]))
    assert angles.max() > 150  # other azimuths turn the camera nearly all the way round


def test_cns_baselines_have_its_median():
    wanted = wanted_baselines("cns", 8, (3.0, 180.0))
    assert wanted.min() == 3 and wanted.max() == 180 and np.median(wanted) == pytest.approx(66)
    assert np.array_equal(wanted_baselines("hemisphere", 3, (30.0, 150.0)), [30, 90, 150])


def test_the_loop_stages_the_perturbation_and_gives_the_controller_the_wrong_k(
    base_file, assets, kinematics
):
    episodes, _ = load_episodes(base_file, None)
    error = IntrinsicsError((1.04, 0.97), (0.01, 0.0))
    episode = episodes[0]
    episode.perturbation = Perturbation(9, intrinsics=error)

    class Recording(OracleController):
        def set_intrinsics(self, K):
            self.K = K

    controller = Recording()
    scene = PandaScene(assets[0], SCENE)
    result = run_episode(episode, assets[0], scene, kinematics, controller)
    expected = error.apply(SCENE.K.double().numpy(), SCENE.image_size)
    assert np.allclose(controller.K, expected) and result.perturbations == "intrinsics"
    assert scene.perturbation is episode.perturbation


def row(kinds: str, strict: bool) -> dict:
    return {"perturbations": kinds, "strict": strict}


def test_the_report_groups_episodes_by_kind_alone_all_together_and_with_each():
    rows = [
        row("light", True),
        row("noise", False),
        row("light+noise", True),
        row("light+noise", False),
        row("none", True),
    ]
    groups = by_perturbation(rows)
    assert list(groups) == ["none", "light", "noise", "all", "with light", "with noise"]
    assert [len(g) for g in groups.values()] == [1, 1, 1, 2, 3, 3]
    assert by_perturbation([row("none", True), row("", True)]) == {}


class Scripted(FineStage):
    """A fine stage that answers a fixed pose (or nothing), doubting it or not."""

    def __init__(self, name, pose, doubtful=False, settled=True):
        self.name, self.pose = name, pose
        self.doubt, self.settles = doubtful, settled

    def next_camera_pose(self, current, target):
        self.doubtful, self.settled = self.doubt, self.settles
        return self.pose


def test_a_chain_lets_the_next_stage_act_where_the_first_doubts_its_estimate():
    first, second = np.eye(4), 2 * np.eye(4)
    chain = StageChain(Scripted("a", first, doubtful=True, settled=False), Scripted("b", second))
    assert chain.next_camera_pose(None, None) is second and chain.settled
    chain = StageChain(Scripted("a", first, doubtful=True, settled=False), Scripted("b", None))
    assert chain.next_camera_pose(None, None) is first and not chain.settled
    chain = StageChain(Scripted("a", first, settled=False), Scripted("b", second))
    assert chain.next_camera_pose(None, None) is first and not chain.settled
    chain = StageChain(Scripted("a", None), Scripted("b", None))
    assert chain.next_camera_pose(None, None) is None and not chain.settled


def test_the_feature_stage_settles_only_where_the_image_agrees(assets):
    """Two renders from one pose: the matches coincide and the stage is settled; seen from 2
    deg away it is not (whatever its estimate says, the pixels are apart)."""
    from wbvs_lightning.geometry import twist_to_transform

    kinematics = PandaKinematics()
    scene = PandaScene(assets[0], RobotSceneConfig(image_size=256))
    here = scene.render(np.asarray(HOME_Q))
    stage = FeatureStage(scene.config.K.numpy())
    assert stage.next_camera_pose(here, here) is not None
    assert stage.settled and not stage.doubtful and stage.pixel_offset < 0.5
    moved = kinematics.camera_pose(torch.tensor([HOME_Q]))[0].double() @ twist_to_transform(
        torch.tensor([0.0, 0.0, 0.0, 0.0, 0.035, 0.0], dtype=torch.float64)
    )
    q = kinematics.solve_camera(moved[None].float()).q[0].numpy()
    there = scene.render(q)
    assert stage.next_camera_pose(there, here) is not None
    assert not stage.settled and stage.pixel_offset > 5  # 2 deg is about 15 px here


def test_the_arm_holds_still_while_the_controller_cannot_act_then_goes_on(
    base_file, assets, kinematics
):
    episodes, _ = load_episodes(base_file, None)

    class BlindAtFirst(OracleController):
        def reset(self):
            self.looks = 0

        def command(self, current, target):
            self.looks += 1
            return None if self.looks <= 2 else super().command(current, target)

    scene = PandaScene(assets[0], SCENE)
    result = run_episode(episodes[0], assets[0], scene, kinematics, BlindAtFirst())
    assert result.stages.startswith("HHC") and result.strict_success
    assert result.step_adds[1] == pytest.approx(result.step_adds[0])  # held: no move

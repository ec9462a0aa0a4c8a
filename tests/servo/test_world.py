"""The camera seam: the servo loop runs on any ``World``, not only SAPIEN's scene."""

import json
import math

import numpy as np
import pytest

from wbvs_lightning.recipe import View
from wbvs_lightning.servo.controllers import OracleController
from wbvs_lightning.servo.loop import LoopConfig, run_episode
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.servo.metrics import appearance_agreement
from wbvs_lightning.servo.world import World
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig

CAMERA = RobotSceneConfig(image_size=32)


class PoseOnlyWorld:
    """A world that draws nothing: the camera's pose from the arm's joints, a grey image with
    the object as a square in its middle, and a flat depth. It counts what the loop asks."""

    config = CAMERA

    def __init__(self, kinematics) -> None:
        self.kinematics = kinematics
        self.staged, self.renders = [], []
        self.T_world_object = np.eye(4)
        self.T_world_object[:2, 3] = CAMERA.object_position

    def stage(self, perturbation) -> None:
        self.staged.append(perturbation)

    def render(self, q, step=None, image_size=None) -> View:
        size = image_size or self.config.image_size
        self.renders.append((step, size))
        mask = np.zeros((size, size), bool)
        mask[size // 4 : 3 * size // 4, size // 4 : 3 * size // 4] = True
        rgb = np.full((size, size, 3), 128, np.uint8)
        depth = np.where(mask, 0.45, 0.0).astype(np.float32)
        pose = self.kinematics.camera_pose(np.asarray(q, np.float64)).astype(np.float32)
        return View(rgb=rgb, mask=mask, depth=depth, T_world_cam=pose)


def test_the_loop_runs_on_a_world_that_is_not_sapien(assets, kinematics):
    (episode,) = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 1, CAMERA, kinematics
    )
    world = PoseOnlyWorld(kinematics)
    assert isinstance(world, World) and isinstance(PandaScene(assets[0], CAMERA), World)
    result = run_episode(episode, assets[0], world, kinematics, OracleController())
    assert result.status == "converged" and result.add < 1e-3
    assert world.staged == [None]  # the episode's (absent) perturbation, once
    # the target image first, then current image k as step k, at the camera's size
    assert world.renders[:2] == [(None, 32), (0, 32)]
    assert [step for step, _ in world.renders[1:]] == list(range(len(world.renders) - 1))


def test_a_servo_run_in_the_mitsuba_world_records_it_and_keeps_to_it(tmp_path, base_file):
    from wbvs_lightning.experiments.servo_run import ServoRunError, default_out, run_benchmark
    from wbvs_lightning.sim.mitsuba_scene import PathTracing

    out = tmp_path / "run"
    tracing = PathTracing(samples=1, max_depth=2)
    kwargs = {"progress": False, "wrist_image_size": 32}
    summary = run_benchmark("oracle", base_file, out, world="mitsuba", tracing=tracing, **kwargs)
    assert summary["overall"]["episodes"] == 2 and summary["overall"]["pcs_0.03"] == 1.0
    identity = json.loads((out / "identity.json").read_text())
    assert identity["world"] == "mitsuba" and identity["tracing"]["samples"] == 1
    with pytest.raises(ServoRunError, match="holds another run .tracing: .* None now"):
        run_benchmark("oracle", base_file, out, **kwargs)  # SAPIEN into the Mitsuba folder
    with pytest.raises(ValueError, match="--world='blender' must be one of sapien, mitsuba"):
        run_benchmark("oracle", base_file, tmp_path / "x", world="blender", **kwargs)
    assert default_out("oracle", "ycb6.json", world="mitsuba").name == "oracle_ycb6_mitsuba"
    assert default_out("oracle", "ycb6.json").name == "oracle_ycb6"


def test_appearance_agreement_known_values():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    mask = np.zeros((40, 40), bool)
    mask[5:35, 5:35] = True
    assert appearance_agreement(rgb, mask, rgb, mask) == pytest.approx(1.0)
    relit = np.clip(0.5 * rgb.astype(float) + 20, 0, 255).astype(np.uint8)  # gain and offset
    assert appearance_agreement(rgb, mask, relit, mask) > 0.99
    assert appearance_agreement(rgb, mask, 255 - rgb, mask) == pytest.approx(-1.0, abs=1e-6)
    other = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    assert abs(appearance_agreement(rgb, mask, other, mask)) < 0.15
    tiny = np.zeros_like(mask)
    tiny[0:7, 0:7] = True  # 49 shared pixels: too few
    assert appearance_agreement(rgb, tiny, rgb, tiny) == -np.inf
    flat = np.full_like(rgb, 90)
    assert appearance_agreement(flat, mask, flat + 30, mask) == 1.0  # both without texture
    assert appearance_agreement(flat, mask, rgb, mask) == 0.0
    half = rgb[::2, ::2]  # another size: resized to the first image's
    assert appearance_agreement(half, mask[::2, ::2], rgb, mask) > 0.5


def test_appearance_agreement_tells_a_twin_side_by_its_print_and_not_by_the_light():
    """A twin side (the same large pattern, another fine print: a can's far side) agrees less
    than the servo's ``agree_ncc``; the same side under a changed light with a shading ramp
    agrees more than its ``sure_ncc``, whatever the image size."""
    import cv2

    from wbvs_lightning.servo.api import ServoConfig

    rng = np.random.default_rng(0)
    size = 192
    large = cv2.GaussianBlur(rng.normal(0, 1, (size, size)), (0, 0), 12)
    large *= 70 / large.std()
    mask = np.zeros((size, size), bool)
    mask[24:168, 40:152] = True

    def side(seed: int) -> np.ndarray:
        strokes = np.random.default_rng(seed).normal(0, 1, (size, size))
        strokes = cv2.GaussianBlur(strokes, (0, 0), 2)
        grey = 120 + large + 10 * strokes / strokes.std()  # grey-level NCC of two sides: 0.96
        return np.repeat(np.clip(grey, 0, 255)[..., None], 3, axis=2).astype(np.uint8)

    target, twin = side(1), side(2)
    ramp = np.linspace(0.8, 1.1, size)[None, :, None]
    relit = np.clip(0.9 * target.astype(np.float64) * ramp + 10, 0, 255).astype(np.uint8)
    config = ServoConfig()
    for scale in (1, 2):  # a look at half the target's size is compared at the object's size
        look, twin_look = relit[::scale, ::scale], twin[::scale, ::scale]
        look_mask = mask[::scale, ::scale]
        assert appearance_agreement(look, look_mask, target, mask) > config.sure_ncc
        assert appearance_agreement(twin_look, look_mask, target, mask) < config.agree_ncc


class OtherSideWorld(PoseOnlyWorld):
    """The object textured; every current image shows it with another texture, as the far
    side of an object that looks alike from two sides would."""

    def render(self, q, step=None, image_size=None) -> View:
        view = super().render(q, step, image_size)
        rng = np.random.default_rng(0 if step is None else 1)
        rgb = rng.integers(0, 256, view.rgb.shape, dtype=np.uint8)
        return View(rgb=rgb, mask=view.mask, depth=view.depth, T_world_cam=view.T_world_cam)


def test_an_end_on_an_image_that_disagrees_is_uncertain_not_converged(assets, kinematics):
    (episode,) = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 1, CAMERA, kinematics
    )
    world = OtherSideWorld(kinematics)
    result = run_episode(episode, assets[0], world, kinematics, OracleController())
    assert result.status == "uncertain" and result.add < 1e-3  # there, but the image says not
    assert abs(result.end_ncc) < 0.2 and math.isnan(result.end_turn_deg)  # oracle: no opinion
    unchecked = LoopConfig(agree_ncc=0.0)
    result = run_episode(episode, assets[0], world, kinematics, OracleController(), unchecked)
    assert result.status == "converged" and math.isnan(result.end_ncc)
    with pytest.raises(ValueError, match="agree_ncc=1.0 must lie in"):
        LoopConfig(agree_ncc=1.0)

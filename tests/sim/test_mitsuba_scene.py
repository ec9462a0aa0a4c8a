"""The Mitsuba world: the same geometry as SAPIEN's scene (camera, mask, depth), an episode's
perturbation staged, seeded Monte Carlo noise, and its checks. Tiny images, 1-4 samples."""

import math

import numpy as np
import pytest

from wbvs_lightning.perturbations import Distractor, LightChange, Occluder, Perturbation
from wbvs_lightning.servo.world import World
from wbvs_lightning.sim import mitsuba_scene
from wbvs_lightning.sim.kinematics import HOME_Q
from wbvs_lightning.sim.mitsuba_scene import (
    MitsubaScene,
    PathTracing,
    RendererMissing,
    find_llvm,
    srgb_encode,
)
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig

CONFIG = RobotSceneConfig(image_size=48)
FEW = PathTracing(samples=2, max_depth=3)
# the home pose looks down at the object; a second pose from the side
SIDE_Q = np.array([0.3, 0.1, -0.2, -2.2, 0.1, 2.4, 0.6])


@pytest.fixture(scope="module")
def worlds(assets):
    return PandaScene(assets[0], CONFIG), MitsubaScene(assets[0], CONFIG, FEW)


def test_it_is_a_world_whose_geometry_is_sapiens(worlds):
    sapien, mitsuba = worlds
    assert isinstance(mitsuba, World)
    for q in (np.array(HOME_Q), SIDE_Q):
        a, b = sapien.render(q), mitsuba.render(q)
        assert b.rgb.dtype == np.uint8 and b.rgb.shape == (48, 48, 3)
        assert b.mask.dtype == bool and b.mask.any()
        assert np.abs(a.T_world_cam - b.T_world_cam).max() < 1e-5
        iou = (a.mask & b.mask).sum() / (a.mask | b.mask).sum()
        assert iou > 0.95
        both = (a.depth > 0) & (b.depth > 0)
        assert both.mean() > 0.9 and np.median(np.abs(a.depth - b.depth)[both]) < 2e-3
    np.testing.assert_array_equal(b.T_world_cam, mitsuba.render(SIDE_Q, 0, 24).T_world_cam)
    assert mitsuba.render(SIDE_Q, 0, 24).rgb.shape == (24, 24, 3)


def test_an_episode_renders_the_same_images_every_time_and_noise_differs_a_frame(worlds):
    _, mitsuba = worlds
    perturbation = Perturbation(5)
    mitsuba.stage(perturbation)
    first = [mitsuba.render(SIDE_Q, step).rgb for step in (None, 0)]
    mitsuba.stage(perturbation)
    again = [mitsuba.render(SIDE_Q, step).rgb for step in (None, 0)]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.abs(first[0].astype(int) - first[1]).mean() > 0.5  # Monte Carlo noise a frame
    mitsuba.stage(None)


def test_the_light_change_lights_only_the_current_images(worlds):
    _, mitsuba = worlds
    dim = LightChange(intensity=0.3, kelvin=6500.0, direction=(0.0, 0.0, -1.0))
    mitsuba.stage(Perturbation(1, light=dim))
    target, current = mitsuba.render(SIDE_Q), mitsuba.render(SIDE_Q, 0)
    assert current.rgb.mean() < 0.75 * target.rgb.mean()
    np.testing.assert_array_equal(target.mask, current.mask)
    warm = LightChange(intensity=1.0, kelvin=2500.0, direction=(0.3, 0.2, -1.0))
    mitsuba.stage(Perturbation(1, light=warm))
    red, _, blue = mitsuba.render(SIDE_Q, 0).rgb.reshape(-1, 3).mean(0)
    assert red > blue + 20  # a warm light
    mitsuba.stage(None)


@pytest.mark.parametrize("shape", ["box", "sphere", "capsule"])
def test_the_occluder_crosses_only_its_steps(worlds, shape):
    sapien, mitsuba = worlds
    occluder = Occluder(
        shape, 0.5, 0.15, 1, 1, (0.5, 0.5), (0.5, 0.5), 0.0, (0.1, 0.6, 0.1)
    )  # one image, step 1, green, across the centre
    mitsuba.stage(Perturbation(2, occluder=occluder))
    clear, hidden = mitsuba.render(np.array(HOME_Q), 0), mitsuba.render(np.array(HOME_Q), 1)
    assert hidden.mask.sum() < 0.5 * clear.mask.sum()
    centre = hidden.depth[20:28, 20:28]
    front = 0.15 - occluder.size_m(CONFIG.fov_deg) / 2  # its centre is depth_m from the camera
    assert (centre > front - 0.005).all() and (centre < 0.15).all()
    red, green, blue = hidden.rgb[20:28, 20:28].reshape(-1, 3).mean(0)
    assert green > red + 40 and green > blue + 40
    assert clear.rgb[20:28, 20:28, 0].mean() > clear.rgb[20:28, 20:28, 1].mean()  # the red box
    sapien.stage(Perturbation(2, occluder=occluder))
    in_sapien = sapien.render(np.array(HOME_Q), 1)
    near = [(view.depth > 0) & (view.depth < 0.16) for view in (in_sapien, hidden)]
    assert (near[0] & near[1]).sum() > 0.9 * (near[0] | near[1]).sum()  # the same shape, place
    for world in worlds:
        world.stage(None)


def test_distractors_stand_on_the_table_beside_the_object(worlds, assets):
    _, mitsuba = worlds
    object_x, object_y = CONFIG.object_position
    beside = Distractor(assets[1].object_id, (object_x, object_y + 0.12), math.pi / 4)
    mitsuba.stage(Perturbation(3, distractors=(beside,)))
    with_it = mitsuba.render(np.array(HOME_Q), 0)
    mitsuba.stage(None)
    without = mitsuba.render(np.array(HOME_Q), 0)
    nearer = (with_it.depth > 0) & (with_it.depth < without.depth - 0.02)
    assert nearer.sum() > 20 and not (nearer & with_it.mask).any()


def test_srgb_known_values():
    np.testing.assert_array_equal(srgb_encode(np.array([0.0, 1.0, 2.0, -1.0])), [0, 255, 255, 0])
    assert srgb_encode(np.array([0.5]))[0] == 188  # 255 * (1.055 * 0.5 ** (1 / 2.4) - 0.055)
    assert srgb_encode(np.array([0.002]))[0] == 7  # the linear toe: 255 * 12.92 * 0.002


def test_bad_settings_and_a_missing_llvm_are_refused(assets, monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="does not draw the arm"):
        MitsubaScene(assets[0], RobotSceneConfig(image_size=32, render_robot=True))
    for bad, field in ({"samples": 0}, "samples"), ({"max_depth": 1}, "max_depth"):
        with pytest.raises(ValueError, match=field):
            PathTracing(**bad)
    own = tmp_path / "libLLVM.so"
    monkeypatch.setenv(mitsuba_scene.LLVM_ENV_VAR, str(own))
    with pytest.raises(RendererMissing, match="is not a file"):
        find_llvm()
    own.write_bytes(b"")
    assert find_llvm() == str(own)  # the user's choice, as given
    monkeypatch.delenv(mitsuba_scene.LLVM_ENV_VAR)
    monkeypatch.setattr(mitsuba_scene.glob, "glob", lambda pattern: ["/usr/lib/libLLVM-15.so"])
    with pytest.raises(RendererMissing, match="apt-get install libllvm19"):
        find_llvm()
    versions = ["/x/libLLVM-14.so.1", "/x/libLLVM-17.so", "/x/libLLVM-19.so"]
    monkeypatch.setattr(mitsuba_scene.glob, "glob", lambda pattern: versions)
    assert find_llvm() == "/x/libLLVM-19.so"

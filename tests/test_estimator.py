"""The Python API answers as the servo controller does, for images of any size and camera."""

import re
from dataclasses import replace

import numpy as np
import pytest
import torch

import wbvs_lightning
from tests.readme import link_checkpoints, readme_example
from wbvs_lightning.estimator import PoseEstimator
from wbvs_lightning.geometry import rotation_translation_to_transform, transform_to_pose7
from wbvs_lightning.servo.controllers import MIN_VISIBLE_SHARE, LearnedController, make_controller
from wbvs_lightning.servo.fine import object_distance
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.scene import ObjectRenderer
from wbvs_lightning.views import MAX_LIGHT_GAIN, match_light


@pytest.fixture(scope="module")
def estimator(checkpoint) -> PoseEstimator:
    return wbvs_lightning.load(checkpoint)


@pytest.fixture(scope="module")
def views(estimator):
    renderer = ObjectRenderer(load_objects(["003_cracker_box"]), estimator.render)
    rng = np.random.default_rng(5)
    return [renderer.sample_view(0, rng) for _ in range(3)]


def test_next_camera_pose_is_the_servo_controllers_command(estimator, views):
    controller = LearnedController(estimator.model, estimator.render, estimator.pair, "ours")
    K = estimator.render.render_K.numpy()
    for current, target in [(views[0], views[1]), (views[2], views[0])]:
        command = controller.command(current, target)
        api = estimator.next_camera_pose(
            current.rgb,
            current.mask,
            target.rgb,
            target.mask,
            current.T_world_cam,
            object_distance(current),
            K,
        )
        assert api.shape == (4, 4) and isinstance(api, np.ndarray)
        np.testing.assert_allclose(api, command.T_world_cam, atol=1e-4)


def test_a_mostly_hidden_object_gets_no_command(estimator, views):
    """A view that shows under a fifth of the object's apparent size in the target (the rest
    behind something in front) is not acted on; a half-hidden one still is. The target is the
    same view unhidden, so the share left is the share of its pixels."""
    controller = LearnedController(estimator.model, estimator.render, estimator.pair, "ours")
    controller.set_intrinsics(estimator.render.render_K.numpy())
    target = views[0]
    rows = np.flatnonzero(views[0].mask.any(1))

    def hidden_below(share: float):
        mask = views[0].mask.copy()
        mask[rows[0] + int(share * len(rows)) :] = False  # the object's rows below, hidden
        return replace(views[0], mask=mask)

    assert controller.command(views[0], target) is not None
    assert controller.command(hidden_below(0.6), target) is not None
    assert controller.command(hidden_below(0.05), target) is None
    everywhere = LearnedController(
        estimator.model, estimator.render, estimator.pair, "ours", min_visible=0.0
    )
    everywhere.set_intrinsics(estimator.render.render_K.numpy())
    assert everywhere.command(hidden_below(0.05), target) is not None


def test_the_visible_share_reaches_the_learned_stage_of_every_controller(checkpoint):
    K = np.diag([100.0, 100.0, 1.0])
    assert make_controller("ours", checkpoint, K).min_visible == MIN_VISIBLE_SHARE
    assert make_controller("ours", checkpoint, K, min_visible=0.0).min_visible == 0.0
    assert make_controller("ours+vs", checkpoint, K, min_visible=0.5).coarse.min_visible == 0.5
    with pytest.raises(ValueError, match=r"min_visible=1.0 must lie in \[0, 1\)"):
        make_controller("ours", checkpoint, K, min_visible=1.0)


def test_a_batch_answers_as_its_items_and_torch_in_gives_torch_out(estimator, views):
    a = np.stack([views[0].rgb, views[1].rgb])
    mask_a = np.stack([views[0].mask, views[1].mask])
    b = np.stack([views[2].rgb, views[2].rgb])
    mask_b = np.stack([views[2].mask, views[2].mask])
    batched = estimator.relative_pose(a, mask_a, b, mask_b, distance_a=[0.3, 0.5])
    for i, distance in enumerate([0.3, 0.5]):
        single = estimator.relative_pose(a[i], mask_a[i], b[i], mask_b[i], distance_a=distance)
        np.testing.assert_allclose(batched[i], single, atol=1e-5)
    chw = torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255
    as_torch = estimator.relative_pose(
        chw, torch.from_numpy(mask_a), b, mask_b, distance_a=[0.3, 0.5]
    )
    assert isinstance(as_torch, torch.Tensor) and as_torch.shape == (2, 4, 4)
    np.testing.assert_allclose(as_torch.numpy(), batched, atol=1e-5)


def test_a_larger_off_centre_canvas_and_a_finer_camera_give_the_same_input(estimator, views):
    """Padding a view into a 3:2 canvas (moving the principal point) changes no ray, and a
    camera of twice the focal length in pixels is area-averaged to the training one."""
    view = views[0]
    K = estimator.render.render_K.numpy().astype(np.float64)
    size = estimator.render.render_size
    canvas = np.zeros((size + 20, size + 60, 3), np.uint8)
    canvas_mask = np.zeros(canvas.shape[:2], bool)
    canvas[7 : 7 + size, 31 : 31 + size], canvas_mask[7 : 7 + size, 31 : 31 + size] = (
        view.rgb,
        view.mask,
    )
    K_canvas = K.copy()
    K_canvas[:2, 2] += [31, 7]
    reference = estimator.prepare(view.rgb, view.mask, K)
    padded = estimator.prepare(canvas, canvas_mask, K_canvas)
    assert (padded["image"] - reference["image"]).abs().mean() < 0.01
    torch.testing.assert_close(padded["centering"], reference["centering"], atol=1e-4, rtol=0)

    fine = np.repeat(np.repeat(view.rgb, 2, 0), 2, 1)
    fine_mask = np.repeat(np.repeat(view.mask, 2, 0), 2, 1)
    K_fine = np.diag([2.0, 2.0, 1.0]) @ K
    doubled = estimator.prepare(fine, fine_mask, K_fine)
    assert (doubled["image"] - reference["image"]).abs().mean() < 0.01
    torch.testing.assert_close(doubled["scale"], reference["scale"], atol=0.0, rtol=0.02)
    # without K the images' size says it: the training field of view at 2x the pixels
    assert (estimator.prepare(fine, fine_mask)["image"] - doubled["image"]).abs().max() < 1e-5


def test_bad_inputs_say_what_is_wrong(estimator, views):
    view = views[0]
    with pytest.raises(ValueError, match=r"need \(H, W, 3\)"):
        estimator.prepare(view.rgb[..., 0], view.mask)
    with pytest.raises(ValueError, match="do not match images"):
        estimator.prepare(view.rgb, view.mask[:10])
    with pytest.raises(ValueError, match="object is not seen"):
        estimator.prepare(view.rgb, np.zeros_like(view.mask))
    with pytest.raises(ValueError, match="rolls=0 must be 1, or more"):
        PoseEstimator(estimator.model, estimator.render, estimator.pair, rolls=0)


def test_every_rolled_copy_is_turned_back_into_the_unrolled_camera(checkpoint, views):
    """With a model that knew the virtual cameras' rotation exactly, every rolled copy, and so
    their mean, gives the true rotation between the real cameras, item by item of a batch."""
    rolled = wbvs_lightning.load(checkpoint, rolls=8)
    assert rolled.pair.centering and wbvs_lightning.load(checkpoint).rolls == 1
    a, mask_a = np.stack([views[0].rgb, views[2].rgb]), np.stack([views[0].mask, views[2].mask])
    b, mask_b = np.stack([views[1].rgb, views[0].rgb]), np.stack([views[1].mask, views[0].mask])

    pairs = [(views[0], views[1]), (views[2], views[0])]
    true = np.stack([np.linalg.inv(src.T_world_cam) @ tar.T_world_cam for src, tar in pairs])

    def exact(src, tar):  # R_vsrc_vtar = R_src_virtual R_src_tar R_tar_virtual^T, row by row
        R_src_tar = torch.from_numpy(true[:, :3, :3]).float().repeat_interleave(8, 0)
        between = src["centering"] @ R_src_tar @ tar["centering"].mT
        return transform_to_pose7(rotation_translation_to_transform(between, torch.zeros(3)))

    rolled.pose_between = lambda src, tar: exact(src, tar).double()
    answer = rolled.relative_pose(a, mask_a, b, mask_b, distance_a=[0.4, 0.6])
    np.testing.assert_allclose(answer[:, :3, :3], true[:, :3, :3], atol=1e-4)


def test_the_readme_example_runs_as_written_without_masks(
    checkpoint, learnt_segmenter, tmp_path, monkeypatch
):
    example = readme_example("relative_pose")
    assert len(example.splitlines()) <= 14 and "mask_" not in example  # no mask given
    monkeypatch.chdir(tmp_path)
    link_checkpoints(example, tmp_path, checkpoint, learnt_segmenter)
    scope: dict = {}
    exec(compile(example, "README.md", "exec"), scope)
    assert scope["T_a_b"].shape == (4, 4)
    np.testing.assert_allclose(
        scope["T_a_b"][:3, :3] @ scope["T_a_b"][:3, :3].T, np.eye(3), atol=1e-6
    )


def bad_inputs(view, K):
    """Each wrong input of the API and the words of its one-line ValueError."""
    rgb = view.rgb
    big = np.zeros((2 * rgb.shape[0], 2 * rgb.shape[1], 3), np.uint8)
    big_mask = np.ones(big.shape[:2], bool)
    nan = rgb.astype(np.float32) / 255
    nan[0, 0, 0] = np.nan
    rank2 = K.copy()
    rank2[2] = 0
    with_nan = K.copy()
    with_nan[0, 2] = np.nan
    return {
        "float 0-255": ({"image_a": rgb.astype(np.float32)}, "divide 0-255 values by 255"),
        "NaN image": ({"image_a": nan}, "NaN or inf"),
        "negative distance": ({"distance_a": -0.5}, "must be finite and > 0"),
        "zero distance": ({"distance_a": 0.0}, "must be finite and > 0"),
        "NaN distance": ({"distance_a": float("nan")}, "must be finite and > 0"),
        "inf distance": ({"distance_a": float("inf")}, "must be finite and > 0"),
        "string distance": ({"distance_a": "1"}, "pass a positive number of metres"),
        "one K for two sizes": ({"image_b": big, "mask_b": big_mask}, "pass K_b"),
        "K all zeros": ({"K": np.zeros((3, 3))}, "finite pinhole matrix"),
        "K of rank 2": ({"K": rank2}, "finite pinhole matrix"),
        "K with a NaN": ({"K": with_nan}, "finite pinhole matrix"),
        "K of another image size": ({"K": 3 * K * [[1], [1], [1 / 3]]}, "principal point"),
        "no mask and no segmenter": ({"mask_a": None, SEGMENTER: False}, "no segmenter is loaded"),
        "no mask and no object id": ({"mask_b": None}, "give object_id"),
        "an object the segmenter does not know": (
            {"mask_a": None, "object_id": "035_power_drill"},
            "not on ['035_power_drill']",
        ),
        "a transposed mask": (
            {"image_a": rgb[:, 8:], "mask_a": view.mask[:, 8:].T, "K": None},
            "a mask has its image's height and width",
        ),
        "a mask of another size": ({"mask_a": view.mask[:-1]}, "do not match images"),
        "a 1 x 1 image": (
            {"image_a": rgb[:1, :1], "mask_a": view.mask[:1, :1]},
            "images of 1x1 px: need at least 16 px a side",
        ),
        "1 x 1 images both": (
            {"image_a": rgb[:1, :1], "mask_a": None, "image_b": rgb[:1, :1], "mask_b": None},
            "need at least 16 px a side",
        ),
        "a float mask of 0.1": (
            {"mask_a": np.full(view.mask.shape, 0.1)},
            "masks of dtype float64: pass bool, or 0 and 1, these hold [0.1]",
        ),
        "a mask of text": ({"mask_a": np.full(view.mask.shape, "x")}, "pass bool, or 0 and 1"),
        "batches of 2 against 3": (
            {
                "image_a": np.stack([rgb] * 2),
                "mask_a": np.stack([view.mask] * 2),
                "image_b": np.stack([rgb] * 3),
                "mask_b": np.stack([view.mask] * 3),
                "distance_a": [0.5, 0.5],
            },
            "2 images a against 3 images b",
        ),
        "an unknown object with masks given": (
            {"object_id": "no_such_object", SEGMENTER: False},
            "object_id='no_such_object' is not one of the model's",
        ),
        "an unknown object with masks and a segmenter": (
            {"object_id": "no_such_object"},
            "not on ['no_such_object']",
        ),
    }


SEGMENTER = "with the segmenter"  # a case's key: False runs it on the model without one
API_CASES = ["float 0-255", "NaN image", "negative distance", "zero distance", "NaN distance"]
API_CASES += ["inf distance", "string distance", "one K for two sizes", "K all zeros"]
API_CASES += ["K of rank 2", "K with a NaN", "K of another image size"]
API_CASES += ["no mask and no segmenter", "no mask and no object id"]
API_CASES += [
    "an object the segmenter does not know",
    "a transposed mask",
    "a mask of another size",
]
API_CASES += ["a 1 x 1 image", "1 x 1 images both", "a float mask of 0.1", "a mask of text"]
API_CASES += ["batches of 2 against 3", "an unknown object with masks given"]
API_CASES += ["an unknown object with masks and a segmenter"]


def relative_pose_of_case(estimator: PoseEstimator, a, b, K, change: dict):
    """``relative_pose`` of views ``a``, ``b`` with one input changed (``estimator`` has a
    segmenter; a case marked ``SEGMENTER: False`` runs without it)."""
    change = dict(change)
    if not change.pop(SEGMENTER, True):
        estimator = PoseEstimator(
            estimator.model, estimator.render, estimator.pair, objects=estimator.objects
        )
    arguments = dict(image_a=a.rgb, mask_a=a.mask, image_b=b.rgb, mask_b=b.mask, K=K)
    return estimator.relative_pose(**(arguments | {"distance_a": 0.5} | change))


@pytest.fixture(scope="module")
def with_segmenter(checkpoint, segmenter_checkpoint) -> PoseEstimator:
    return wbvs_lightning.load(checkpoint, segmenter=segmenter_checkpoint)


@pytest.mark.parametrize("case", API_CASES)
def test_a_wrong_input_is_a_one_line_value_error_not_a_wrong_pose(with_segmenter, views, case):
    K = with_segmenter.render.render_K.numpy().astype(np.float64)
    cases = bad_inputs(views[0], K)
    assert list(cases) == API_CASES
    change, words = cases[case]
    with pytest.raises(ValueError, match=re.escape(words)) as error:
        relative_pose_of_case(with_segmenter, views[0], views[1], K, change)
    assert "\n" not in str(error.value)


def test_a_segmenter_of_other_objects_than_the_model_is_refused_at_load(checkpoint, tmp_path):
    from tests.segmenter import fit_segmenter

    mustard = fit_segmenter(tmp_path, "--data.objects=[006_mustard_bottle]")
    with pytest.raises(ValueError, match=r"trained on \['006_mustard_bottle'\], not on"):
        wbvs_lightning.load(checkpoint, segmenter=mustard)


def test_left_out_masks_are_the_segmenters(with_segmenter, views, monkeypatch):
    """Without masks the API answers as with the segmenter's masks passed in."""
    a, b = views[0], views[1]
    K = with_segmenter.render.render_K.numpy()
    found = {"003_cracker_box": [a.mask, b.mask]}
    monkeypatch.setattr(
        with_segmenter.segmenter, "masks", lambda images, object_id: found[object_id].pop(0)[None]
    )
    segmented = with_segmenter.relative_pose(
        a.rgb, None, b.rgb, None, K, 0.5, object_id="003_cracker_box"
    )
    given = with_segmenter.relative_pose(a.rgb, a.mask, b.rgb, b.mask, K, 0.5)
    np.testing.assert_allclose(segmented, given, atol=1e-6)


def test_next_camera_pose_refuses_a_non_rigid_camera_pose(estimator, views):
    view = views[0]
    for pose in (2 * np.eye(4), np.full((4, 4), np.nan), np.eye(3)):
        with pytest.raises(ValueError, match="rigid"):
            estimator.next_camera_pose(view.rgb, view.mask, view.rgb, view.mask, pose, 0.5)


def test_float_images_in_0_1_answer_as_their_uint8(estimator, views):
    a, b = views[0], views[1]
    as_uint8 = estimator.relative_pose(a.rgb, a.mask, b.rgb, b.mask, distance_a=0.5)
    as_float = estimator.relative_pose(a.rgb / 255.0, a.mask, b.rgb / 255.0, b.mask, distance_a=0.5)
    np.testing.assert_allclose(as_float, as_uint8, atol=1e-6)


def _relit(rgb: np.ndarray, gains) -> np.ndarray:
    return np.clip(np.rint(rgb * np.asarray(gains)), 0, 255).astype(np.uint8)


def test_match_light_undoes_a_change_of_light_seen_around_the_object():
    rng = np.random.default_rng(3)
    reference = rng.integers(40, 180, (2, 96, 96, 3)).astype(np.uint8)
    masks = np.zeros((2, 96, 96), bool)
    masks[:, 30:60, 20:70] = True
    gains = [[0.5, 0.8, 1.3], [1.2, 1.0, 0.4]]
    relit = np.stack([_relit(image, g) for image, g in zip(reference, gains, strict=True)])
    matched = match_light(relit, masks, reference, masks)
    # the object's pixels too: one gain per channel, read from the scene around it
    assert np.abs(matched.astype(int) - reference).max() <= 3
    assert np.abs(matched.astype(int) - reference).mean() < 1.0

    # one reference for a batch of images of another size (the same scene at 2x the pixels)
    def doubled(array):
        return np.repeat(np.repeat(array, 2, 1), 2, 2)

    large = match_light(doubled(relit), doubled(masks), reference[1:], masks[1:])
    assert large.shape == doubled(relit).shape
    assert np.abs(large[1].astype(int) - doubled(reference)[1]).mean() < 1.0
    np.testing.assert_array_equal(match_light(reference, masks, reference, masks), reference)


def test_match_light_leaves_what_only_the_object_or_only_its_surroundings_show():
    """Another face of the object, or another surface around it, is the view's, not the
    light's; a change both show is the light's, its gains clipped."""
    masks = np.zeros((1, 64, 64), bool)
    masks[:, 20:40, 20:40] = True
    image = np.full((1, 64, 64, 3), 100, np.uint8)
    other_face = image.copy()
    other_face[masks] = [180, 60, 100]
    np.testing.assert_array_equal(match_light(image, masks, other_face, masks), image)
    other_table = np.where(masks[..., None], image, np.uint8(160))
    np.testing.assert_array_equal(match_light(image, masks, other_table, masks), image)
    mixed = np.where(masks[..., None], np.uint8(50), image + np.uint8(100))  # darker, brighter
    np.testing.assert_array_equal(match_light(image, masks, mixed, masks), image)
    dark = np.full((1, 64, 64, 3), 10, np.uint8)
    bright = np.full((1, 64, 64, 3), 250, np.uint8)
    # 250 / 10 on both regions, clipped to MAX_LIGHT_GAIN
    assert (match_light(dark, masks, bright, masks) == 10 * MAX_LIGHT_GAIN).all()
    nowhere = np.zeros_like(masks)
    np.testing.assert_array_equal(match_light(dark, nowhere, bright, nowhere), dark)


def test_a_current_image_under_another_light_gives_the_same_command(estimator, views):
    """The servo controller and the API bring the current image back to the target's light
    before the model sees it; turned off, the model sees the changed colours."""
    current, target = views[0], views[1]
    relit = replace(current, rgb=_relit(current.rgb, [0.6, 0.9, 1.4]))
    assert np.median(current.rgb[~current.mask], 0).min() > 20  # a scene to read it from
    on = LearnedController(estimator.model, estimator.render, estimator.pair, "ours")
    off = LearnedController(
        estimator.model, estimator.render, estimator.pair, "ours", match_light=False
    )
    K = estimator.render.render_K.numpy()
    for controller in (on, off):
        controller.set_intrinsics(K)
    same = on.command(current, target).T_world_cam
    np.testing.assert_allclose(on.command(relit, target).T_world_cam, same, atol=2e-3)
    api = estimator.relative_pose(relit.rgb, relit.mask, target.rgb, target.mask)
    plain = estimator.relative_pose(current.rgb, current.mask, target.rgb, target.mask)
    np.testing.assert_allclose(api, plain, atol=2e-3)
    seen = off._prepare(relit, K)["image"]
    assert (seen - off._prepare(current, K)["image"]).abs().max() > 0.1

"""The servo as a stateful object for any camera: its statuses, moves in the current camera's
frame, bounds, returns, holds and the check on the image, with scripted stages."""

import math
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from tests.readme import link_checkpoints, readme_example
from wbvs_lightning.geometry import geodesic_angle, rotation_translation_to_transform
from wbvs_lightning.geometry.rotations import axis_angle_to_matrix
from wbvs_lightning.recipe import View
from wbvs_lightning.servo.api import STATUSES, Servo, ServoConfig, load_servo
from wbvs_lightning.servo.controllers import Command, Controller

SIZE = 48
K = np.array([[40.0, 0, SIZE / 2], [0, 40.0, SIZE / 2], [0, 0, 1]])


def move(angle_deg: float = 0.0, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A move in the camera frame: a turn about the camera's y axis and a shift (m)."""
    rotation = axis_angle_to_matrix(torch.tensor([0.0, math.radians(angle_deg), 0.0]))
    return rotation_translation_to_transform(rotation, torch.tensor(shift)).double().numpy()


class Scripted(Controller):
    """Answers the moves it was given, in the current camera's frame, one a look (``None``:
    it cannot act); records what it was told."""

    name = "scripted"

    def __init__(
        self, moves: list[np.ndarray | None], final: bool = True, turn_deg: float | None = None
    ) -> None:
        self.moves, self.final, self.turn_deg = list(moves), final, turn_deg
        self.intrinsics: list[np.ndarray] = []
        self.returns = self.resets = 0

    def learned_turn_deg(self, current: View, target: View) -> float | None:
        return self.turn_deg

    def reset(self) -> None:
        self.resets += 1

    def set_intrinsics(self, K: np.ndarray) -> None:
        self.intrinsics.append(K)

    def returned(self) -> None:
        self.returns += 1

    def command(self, current: View, target: View) -> Command | None:
        T_cur_next = self.moves.pop(0)
        if T_cur_next is None:
            return None
        return Command(current.T_world_cam.astype(np.float64) @ T_cur_next, "fine", self.final)


def textured(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (SIZE, SIZE, 3), dtype=np.uint8)
    mask = np.zeros((SIZE, SIZE), bool)
    mask[8:40, 8:40] = True
    return rgb, np.where(mask, 0.5, 0.0).astype(np.float32), mask


def servo_of(
    moves, config: ServoConfig = ServoConfig(), final: bool = True, turn_deg: float | None = None
) -> Servo:
    servo = Servo(Scripted(moves, final, turn_deg), config=config)
    rgb, depth, mask = textured(0)
    servo.set_target(rgb, depth, K, mask)
    return servo


def look(servo: Servo, seed: int = 0, **kwargs):
    rgb, depth, mask = textured(seed)
    return servo.step(rgb, depth, mask=mask, **kwargs)


def test_a_small_final_move_ends_converged_on_the_next_look_only_where_the_image_agrees():
    servo = servo_of([move(0.1), move(0.1)])
    first = look(servo)
    assert first.status == "fine" and not first.done and servo.settling
    assert look(servo).status == "converged"  # the same image as the target
    servo = servo_of([move(0.1)])
    look(servo)
    assert look(servo, seed=1).status == "uncertain"  # another image
    servo = servo_of([move(0.1), move(0.1)])
    look(servo)
    assert look(servo, full_move=False).status == "fine"  # it stopped short: not settled
    off = servo_of([move(0.1)], ServoConfig(agree_ncc=0))
    look(off)
    assert look(off, seed=1).status == "converged"  # no check


@pytest.mark.parametrize(
    ("turn_deg", "agree_turn_deg", "own_share", "end"),
    [
        (None, 90.0, 0.7, "converged"),
        (20.0, 90.0, 0.7, "converged"),
        (170.0, 90.0, 0.7, "uncertain"),
        (170.0, 90.0, 1.0, "converged"),
        (170.0, 180.0, 0.7, "converged"),
    ],
)
def test_the_learned_stage_vetoes_an_end_where_it_sees_a_large_turn_left(
    turn_deg, agree_turn_deg, own_share, end
):
    """A look that agrees with the target, but not near-perfectly (``own_share`` of the
    target's texture: NCC 0.92, between ``agree_ncc`` and ``sure_ncc``), ends ``uncertain``
    where the learned stage estimates the target half a turn away (a can printed alike on both
    sides); no learned stage, or one that cannot act (``None``), leaves the image check alone,
    and the target's own image (NCC 1) overrules the learned stage."""
    config = ServoConfig(agree_turn_deg=agree_turn_deg)
    servo = servo_of([move(0.1)], config, turn_deg=turn_deg)
    look(servo)
    (own, depth, mask), (other, _, _) = textured(0), textured(1)
    rgb = (own_share * own + (1 - own_share) * other.astype(np.float64)).astype(np.uint8)
    answer = servo.step(rgb, depth, mask=mask)
    assert answer.status == end
    # what decided it comes with the end
    assert answer.agreement == pytest.approx(0.92 if own_share < 1 else 1, abs=0.03)
    asked = turn_deg is not None and agree_turn_deg < 180
    assert answer.learned_turn_deg == turn_deg if asked else math.isnan(answer.learned_turn_deg)


def test_a_large_move_is_not_the_end_and_a_move_is_in_the_current_cameras_frame():
    turn = move(5.0, (0.02, 0.0, 0.0))
    servo = servo_of([turn, turn])
    first = look(servo)
    np.testing.assert_allclose(first.T_cur_next, turn, atol=1e-6)
    assert not servo.settling
    # the same camera-frame move wherever the camera is in the world
    T_world_cam = move(40.0, (0.3, -0.2, 0.5)).astype(np.float32)
    second = look(servo, T_world_cam=T_world_cam)
    np.testing.assert_allclose(second.T_cur_next, turn, atol=1e-5)


def test_every_move_is_finite_and_within_the_configured_bounds():
    config = ServoConfig(max_translation_m=0.05, max_rotation_deg=10.0)
    wide = [move(120.0, (0.5, 0.1, -0.3)), move(-60.0), move(0.0, (0.0, 0.0, 0.9))]
    nan = np.full((4, 4), np.nan)
    servo = servo_of([*wide, nan], config)
    for _ in wide:
        answer = look(servo)
        assert np.isfinite(answer.T_cur_next).all()
        assert np.linalg.norm(answer.T_cur_next[:3, 3]) <= 0.05 + 1e-9
        eye = torch.eye(3, dtype=torch.float64)
        angle = geodesic_angle(eye, torch.from_numpy(answer.T_cur_next[:3, :3]))
        assert math.degrees(float(angle)) <= 10.0 + 1e-6
    answer = look(servo)  # a non-finite estimate: the servo cannot act on it
    assert answer.status == "return" and np.isfinite(answer.T_cur_next).all()


def test_it_moves_back_after_a_move_that_lost_the_object_then_halves_the_next_move():
    ahead = move(0.0, (0.0, 0.0, 0.1))
    servo = servo_of([ahead, None, ahead, None, ahead, None, None])
    controller = servo.controller
    assert look(servo).status == "fine"
    back = look(servo)
    assert back.status == "return" and controller.returns == 1
    np.testing.assert_allclose(back.T_cur_next, np.linalg.inv(ahead), atol=1e-9)
    np.testing.assert_allclose(look(servo).T_cur_next[:3, 3], [0, 0, 0.05], atol=1e-9)
    assert look(servo).status == "return"
    np.testing.assert_allclose(look(servo).T_cur_next[:3, 3], [0, 0, 0.025], atol=1e-9)
    # two returns in a row used up: it holds still instead
    assert look(servo).status == "hold"
    np.testing.assert_array_equal(look(servo).T_cur_next, np.eye(4))


def test_it_holds_still_then_ends_lost_when_the_object_stays_unseen():
    servo = servo_of([None] * 3, ServoConfig(hold_steps=2))
    statuses = [look(servo).status for _ in range(3)]
    assert statuses == ["hold", "hold", "lost"]
    assert set(statuses) <= set(STATUSES)


def test_the_target_sets_the_intrinsics_and_a_look_of_another_size_scales_its_own():
    servo = servo_of([move(1.0)])
    controller = servo.controller
    np.testing.assert_allclose(controller.intrinsics[-1], K)
    assert controller.resets == 1
    small = np.zeros((SIZE // 2, SIZE // 2, 3), np.uint8)
    mask = np.ones((SIZE // 2, SIZE // 2), bool)
    K_small = np.diag([0.5, 0.5, 1.0]) @ K
    K_small[0, 0] *= 1.1  # the camera's focal length changed (zoom)
    servo.step(small, np.full(mask.shape, 0.5), K=K_small, mask=mask)
    expected = K.copy()
    expected[0, 0] *= 1.1
    np.testing.assert_allclose(controller.intrinsics[-1], expected)


def test_a_depth_cameras_holes_are_no_depth():
    servo = servo_of([move(1.0)])
    rgb, depth, mask = textured(0)
    depth[0, :3] = [np.nan, np.inf, -1.0]
    servo.step(rgb, depth, mask=mask)
    assert (servo.current.depth[0, :3] == 0).all() and np.isfinite(servo.current.depth).all()


def _bad(call, *args, **kwargs):
    return lambda: call(*args, **kwargs)


def servo_cases() -> dict[str, tuple]:
    """Each wrong use of the servo API (a bad setting, a call out of order, a bad input): a
    function making it, and the words of its one ``ValueError``."""
    rgb, depth, mask = textured(0)
    fresh = Servo(Scripted([]))
    return {
        "no largest move": (_bad(ServoConfig, max_translation_m=0.0), "the largest move a step"),
        "a largest turn of 270 deg": (
            _bad(ServoConfig, max_rotation_deg=270.0),
            "the largest move a step",
        ),
        "a largest move below the stop": (
            _bad(ServoConfig, max_translation_m=0.001),
            "could never converge",
        ),
        "a gain above 1": (_bad(ServoConfig, fine_gain=1.5), "must lie in (0, 1]"),
        "an image check of 1": (_bad(ServoConfig, agree_ncc=1.0), "must lie in [0, 1)"),
        "a sure agreement below the check": (
            _bad(ServoConfig, agree_ncc=0.8, sure_ncc=0.7),
            "must lie in [agree_ncc=0.8, 1]",
        ),
        "a learned check of 0 deg": (
            _bad(ServoConfig, agree_turn_deg=0.0),
            "must lie in (0, 180] (180: no check)",
        ),
        "a look before the target": (
            _bad(fresh.step, rgb, depth, mask=mask),
            "call set_target",
        ),
        "no mask and no segmenter": (
            _bad(fresh.set_target, rgb, depth, K),
            "load the servo with a segmenter",
        ),
        "depth of another size": (
            _bad(fresh.set_target, rgb, depth[:, :10], K, mask),
            "depth of shape",
        ),
        "K all zeros": (_bad(fresh.set_target, rgb, depth, np.zeros((3, 3)), mask), "pinhole"),
        "unreachable before a look": (_bad(servo_of([]).unreachable), "call step"),
        "a transposed mask": (
            _bad(fresh.set_target, rgb[:, 8:], depth[:, 8:], K, mask[:, 8:].T),
            "a mask has its image's height and width",
        ),
        "a controller that is not learned": (
            _bad(load_servo, "any.ckpt", controller="features"),
            "load_servo needs a learned one",
        ),
    }


SERVO_CASES = list(servo_cases())


@pytest.mark.parametrize("case", SERVO_CASES)
def test_a_wrong_use_is_refused_with_what_to_do(case):
    make, words = servo_cases()[case]
    with pytest.raises(ValueError, match=re.escape(words)):
        make()


def test_the_readme_servo_example_runs_from_mitsubas_free_flying_camera(
    checkpoint, learnt_segmenter, tmp_path, monkeypatch
):
    """The README's servo example as written, on the tiny model and segmenter, its images
    shrunk to 64 px at 2 samples a pixel: every answer is a status, every move finite and
    within the default bounds, and it stops at an end or after its 30 looks."""
    pytest.importorskip("mitsuba")
    example = readme_example("load_servo")
    assert "sapien" not in example.lower() and "PandaScene" not in example
    example = example.replace("image_size=224", "image_size=64").replace("samples=16", "samples=2")
    monkeypatch.chdir(tmp_path)
    link_checkpoints(example, tmp_path, checkpoint, learnt_segmenter)
    answers = []
    step = Servo.step

    def recorded(self, *args, **kwargs):
        answers.append(step(self, *args, **kwargs))
        return answers[-1]

    monkeypatch.setattr(Servo, "step", recorded)
    scope: dict = {}
    exec(compile(example, "README.md", "exec"), scope)
    config = ServoConfig()
    assert answers and (answers[-1].done or len(answers) == 30)
    for answer in answers:
        assert answer.status in STATUSES
        assert np.isfinite(answer.T_cur_next).all()
        assert np.linalg.norm(answer.T_cur_next[:3, 3]) <= config.max_translation_m + 1e-9
        cosine = (np.trace(answer.T_cur_next[:3, :3]) - 1) / 2
        assert math.degrees(math.acos(np.clip(cosine, -1, 1))) <= config.max_rotation_deg + 1e-6
    assert torch.isfinite(scope["T_world_cam"]).all()


def test_the_readme_servo_example_imports_no_sapien():
    """Its imports, and a Mitsuba render from a free camera, in a fresh interpreter."""
    pytest.importorskip("mitsuba")
    example = readme_example("load_servo")
    imports = [line for line in example.splitlines() if line.startswith(("import ", "from "))]
    script = "\n".join(
        [
            *imports,
            "import sys, numpy",
            "asset = load_objects(['003_cracker_box'])[0]",
            "world = MitsubaScene(asset, RobotSceneConfig(image_size=32), PathTracing(samples=1))",
            "world.render_at(numpy.eye(4))",
            "print('sapien' in sys.modules)",
        ]
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=300
    )
    assert done.stdout.strip().splitlines()[-1] == "False"

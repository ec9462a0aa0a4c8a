"""The whole servo controller for any camera: ``load_servo(checkpoint, segmenter=...)`` gives a
``Servo`` (``ours+vs`` by default: the learned stage, the hand-over, the fine stages and the
check on the image). Set the target image once; give it each new look; it answers the next
camera move in the current camera's frame and where the servo stands. The benchmark's loop
(``loop.EpisodeRun``) drives this same object; only the arm, IK and the images are the loop's.

Conventions (``docs/conventions.md``): ``T_a_b`` ``(4, 4)`` float64 maps points of frame ``b``
into frame ``a``; cameras are OpenCV (x right, y down, z forward; pixel centres at ``+0.5``);
``K`` is the OpenCV intrinsics of the images passed; depth is metres along the optical axis.
"""

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..estimator import Array, batched_images, batched_masks, checked_intrinsics, to_numpy
from ..geometry import transform_interpolate, transform_to_bounded
from ..masks import MaskPredictor
from ..recipe import View
from .controllers import (
    DEFAULT_FINE,
    HANDOVER_DEG,
    HANDOVER_M,
    LEARNED_MODELS,
    Command,
    Controller,
    HybridController,
    LearnedController,
    make_controller,
)
from .metrics import appearance_agreement, pose_errors

MOVES = ("coarse", "fine", "return")  # the statuses that come with a move to make
ENDS = ("converged", "uncertain", "lost", "unreachable")  # the statuses that end a servo
STATUSES = (*MOVES, "hold", *ENDS)


@dataclass(frozen=True)
class ServoConfig:
    """How the servo acts on its stages' estimates. ``coarse_gain`` / ``fine_gain``: the share of
    each stage's estimated move a step makes. Each move is at most ``max_translation_m`` and
    ``max_rotation_deg`` (``geometry.transform_to_bounded``). A stage whose move is ``final``
    ends the servo once its estimated move is below ``stop_translation_m`` and
    ``stop_rotation_deg``: the next look, if the arm made that move in full, ends it
    ``converged`` where the object's whole appearance agrees with the target image's
    (``metrics.appearance_agreement`` at least ``agree_ncc``; 0: no check), else
    ``uncertain``: a fine stage's matches can agree on the wrong side of a symmetric-looking
    object. An agreement below ``sure_ncc`` is not proof enough: the learned stage, asked on
    that look, must then estimate a turn to the target below ``agree_turn_deg`` (180: no
    check). A can printed alike on both sides, seen half a turn off, passes the first check,
    not the second; the learned stage's estimate, far off now and then where the image
    agrees, does not overrule a near-perfect image. Where
    it cannot act just after a move (the move lost the object: a wrong estimate), it first
    moves back (``return``) and makes the next move at half the length, up to ``returns``
    times in a row; otherwise it holds still (``hold``) up to ``hold_steps`` looks in a row
    before it ends ``lost``."""

    coarse_gain: float = 1.0
    fine_gain: float = 1.0
    stop_translation_m: float = 0.002
    stop_rotation_deg: float = 0.3
    hold_steps: int = 5
    returns: int = 2
    agree_ncc: float = 0.87
    sure_ncc: float = 0.95
    agree_turn_deg: float = 120.0
    max_translation_m: float = 1.0
    max_rotation_deg: float = 180.0

    def __post_init__(self) -> None:
        for key in ("coarse_gain", "fine_gain"):
            if not 0 < getattr(self, key) <= 1:
                raise ValueError(f"{key}={getattr(self, key)} must lie in (0, 1]")
        if self.stop_translation_m <= 0 or self.stop_rotation_deg <= 0:
            raise ValueError("stop_translation_m and stop_rotation_deg must be positive")
        if self.hold_steps < 0:
            raise ValueError(f"hold_steps={self.hold_steps} must be >= 0")
        if self.returns < 0:
            raise ValueError(f"returns={self.returns} must be >= 0")
        if not 0 <= self.agree_ncc < 1:
            raise ValueError(f"agree_ncc={self.agree_ncc} must lie in [0, 1) (0: no check)")
        if not self.agree_ncc <= self.sure_ncc <= 1:
            raise ValueError(
                f"sure_ncc={self.sure_ncc} must lie in [agree_ncc={self.agree_ncc}, 1] (1: the "
                "learned stage is asked on every end)"
            )
        if not 0 < self.agree_turn_deg <= 180:
            raise ValueError(
                f"agree_turn_deg={self.agree_turn_deg} must lie in (0, 180] (180: no check)"
            )
        if not (self.max_translation_m > 0 and 0 < self.max_rotation_deg <= 180):
            raise ValueError(
                f"max_translation_m={self.max_translation_m} must be > 0 and "
                f"max_rotation_deg={self.max_rotation_deg} in (0, 180]: the largest move a step"
            )
        if self.max_translation_m < self.stop_translation_m:
            raise ValueError(
                f"max_translation_m={self.max_translation_m} is below stop_translation_m="
                f"{self.stop_translation_m}: the servo could never converge"
            )

    def gain(self, stage: str) -> float:
        return self.fine_gain if stage == "fine" else self.coarse_gain


@dataclass
class ServoStep:
    """What a look gives: ``T_cur_next`` ``(4, 4)`` float64, the move to make, in the current
    camera's frame (the identity unless ``status`` is a move), and ``status``: ``coarse`` /
    ``fine`` (that stage's move), ``return`` (back to where the last move started: it lost
    the object), ``hold`` (stay and look again), or the end: ``converged``, ``uncertain``
    (settled, but the image, or the learned stage, disagrees with the target), ``lost`` (the
    object not seen for ``hold_steps`` looks), ``unreachable`` (``Servo.unreachable``: no other
    move is left).
    ``segment_ms`` / ``estimate_ms``: the time of this look's segmentation and decision. At
    an end after a small final move, what decided it: ``agreement``, the image check's NCC,
    and ``learned_turn_deg``, the learned stage's estimate of the turn left (NaN where not
    made)."""

    T_cur_next: np.ndarray
    status: str
    segment_ms: float = 0.0
    estimate_ms: float = 0.0
    agreement: float = math.nan
    learned_turn_deg: float = math.nan

    @property
    def done(self) -> bool:
        return self.status in ENDS


def _depth(depth: Array, rgb: np.ndarray) -> np.ndarray:
    """float32 ``(H, W)`` metres of ``rgb``'s size; NaN, inf and negative values (a depth
    camera's holes) become 0, no depth."""
    values = to_numpy(depth)
    if values.dtype.kind not in "fiu" or values.shape != rgb.shape[1:3]:
        raise ValueError(
            f"depth of shape {values.shape} and dtype {values.dtype}: pass metres along the "
            f"optical axis, one value a pixel of the {rgb.shape[2]}x{rgb.shape[1]} image"
        )
    values = values.astype(np.float32)
    return np.where(np.isfinite(values) & (values > 0), values, 0).astype(np.float32)


IDENTITY = np.eye(4)


class Servo:
    """A stateful servo controller: ``set_target`` once, then ``step`` at each look.

    ``controller``: its stages (``make_controller``); ``segmenter``: finds the object's mask
    where a look comes without one; ``config``: how it acts (``ServoConfig``)."""

    def __init__(
        self,
        controller: Controller,
        segmenter: MaskPredictor | None = None,
        config: ServoConfig = ServoConfig(),
    ) -> None:
        self.controller, self.segmenter, self.config = controller, segmenter, config
        self.target: View | None = None
        self.object_id: str | None = None
        self._restart()

    def _restart(self) -> None:
        self.current: View | None = None  # the last look, with the mask the servo acted on
        self._settling, self.held, self.returns_in_row = False, 0, 0
        self.last_move: np.ndarray | None = None  # (4, 4), the last move answered
        self.last_status = ""

    @property
    def name(self) -> str:
        return self.controller.name

    @property
    def look_size(self) -> int | None:
        """The size (px) the next image may be reduced to, where the stage acting next needs
        less than the camera's resolution (the target image's); ``None``: the camera's own."""
        size = self.controller.look_size()
        if size is None or (self.target is not None and size >= len(self.target.rgb)):
            return None
        return size

    @property
    def settling(self) -> bool:
        """Whether the last move was a small final one: the next look ends the servo."""
        return self._settling

    def set_target(
        self,
        rgb: Array,
        depth: Array,
        K: Array,
        mask: Array | None = None,
        object_id: str | None = None,
        T_world_cam: Array | None = None,
    ) -> None:
        """The image to servo to, and a fresh start. ``rgb`` ``(H, W, 3)`` uint8 (or floats in
        [0, 1]); ``depth`` ``(H, W)`` metres; ``K`` ``(3, 3)``, the camera's intrinsics at this
        size (later looks of another size scale it); ``mask`` ``(H, W)`` bool, the object's
        pixels (``None``: the segmenter's mask of ``object_id``). ``T_world_cam``: the
        camera's pose where known (only the ``oracle`` controller uses it)."""
        if object_id is not None and self.segmenter is not None:
            self.segmenter.check_objects([object_id], "object_id")
        image = batched_images(rgb)
        K = checked_intrinsics(K, image)[0].double().numpy()
        self.target, _ = self._view(image, depth, mask, T_world_cam, object_id)
        self.object_id = object_id
        self.controller.set_intrinsics(K)
        self.controller.reset()
        self._restart()

    def step(
        self,
        rgb: Array,
        depth: Array,
        K: Array | None = None,
        mask: Array | None = None,
        full_move: bool = True,
        T_world_cam: Array | None = None,
    ) -> ServoStep:
        """The next move from a look: ``rgb``, ``depth``, ``mask`` as for ``set_target`` (any
        size); ``K``: this image's intrinsics where they changed (``None``: the target's,
        scaled to this size). ``full_move``: whether the arm made the whole of the last move
        (``False`` where it stopped short): only then may a small final move end the servo."""
        if self.target is None:
            raise ValueError("no target yet: call set_target(rgb, depth, K) first")
        image = batched_images(rgb)
        if K is not None:
            self._believe(checked_intrinsics(K, image)[0].double().numpy(), image)
        self.current, segment_s = self._view(image, depth, mask, T_world_cam, self.object_id)
        if self._settling and full_move:
            self._settling = False
            started = time.perf_counter()
            agreement, turn = self._end_check()
            estimate_ms = 1000 * (time.perf_counter() - started)
            end = "converged" if self._agrees(agreement, turn) else "uncertain"
            answer = ServoStep(IDENTITY.copy(), end, 1000 * segment_s, estimate_ms, agreement, turn)
            return self._answer(answer)
        self._settling = False
        started = time.perf_counter()
        command = self.controller.command(self.current, self.target)
        estimate_ms = 1000 * (time.perf_counter() - started)
        if command is None or not np.isfinite(command.T_world_cam).all():
            answer = self._stand()
        else:
            self.held = 0
            if self.last_status != "return":
                self.returns_in_row = 0  # the last move kept the object in view
            answer = self._move(command)
        answer.segment_ms, answer.estimate_ms = 1000 * segment_s, estimate_ms
        return self._answer(answer)

    def unreachable(self) -> ServoStep:
        """Another move from the last look, the last one proving out of the arm's reach (even
        backed off), or the end ``unreachable`` where there is none."""
        if self.current is None or self.target is None:
            raise ValueError("no look yet: call step(rgb, depth) first")
        started = time.perf_counter()
        command = self.controller.unreachable(self.current, self.target)
        estimate_ms = 1000 * (time.perf_counter() - started)
        if command is None or not np.isfinite(command.T_world_cam).all():
            answer = ServoStep(IDENTITY.copy(), "unreachable")
        else:
            answer = self._move(command)
        answer.estimate_ms = estimate_ms
        return self._answer(answer)

    def _answer(self, answer: ServoStep) -> ServoStep:
        self.last_status = answer.status
        return answer

    def _view(
        self, image: np.ndarray, depth, mask, T_world_cam, object_id: str | None
    ) -> tuple[View, float]:
        """The look as a ``View`` (its mask the segmenter's where none is given) and the
        seconds its segmentation took."""
        depth = _depth(depth, image)
        started = time.perf_counter()
        if mask is None:
            if self.segmenter is None or object_id is None:
                raise ValueError(
                    "a look came without a mask: pass the object's mask, or load the servo with "
                    "a segmenter (load_servo(ckpt, segmenter=...)) and give set_target an "
                    "object_id"
                )
            found = self.segmenter.masks(image, object_id, depth[None])[0]
        else:
            found = batched_masks(mask, image)[0]
        segment_s = time.perf_counter() - started if mask is None else 0.0
        pose = IDENTITY if T_world_cam is None else np.asarray(T_world_cam, np.float64)
        view = View(image[0], found, depth, pose.astype(np.float32))
        return view, segment_s

    def _believe(self, K: np.ndarray, image: np.ndarray) -> None:
        """Take ``K`` of ``image``'s size as the camera's from now on (scaled to the target's
        size, the size the controller's ``K`` is of)."""
        (height, width), target = image.shape[1:3], self.target.rgb.shape[:2]
        K = np.diag([target[1] / width, target[0] / height, 1.0]) @ K
        self.controller.set_intrinsics(K)

    def _move(self, command: Command) -> ServoStep:
        """The command as a move from the current camera: its stage's gain of the estimated
        move, halved for each return in a row, then bounded."""
        eye = torch.eye(4, dtype=torch.float64)
        T_world_cur = torch.from_numpy(np.asarray(self.current.T_world_cam, np.float64))
        T_world_command = torch.from_numpy(np.asarray(command.T_world_cam, np.float64))
        estimated = torch.linalg.inv(T_world_cur) @ T_world_command
        rotation, translation = pose_errors(estimated[None], eye[None])
        config = self.config
        small = (
            float(translation[0]) < config.stop_translation_m
            and math.degrees(float(rotation[0])) < config.stop_rotation_deg
        )
        share = config.gain(command.stage) * 0.5**self.returns_in_row
        move = estimated
        if share < 1:
            move = transform_interpolate(eye, estimated, torch.tensor(share, dtype=torch.float64))
        move = transform_to_bounded(
            move, config.max_translation_m, math.radians(config.max_rotation_deg)
        ).numpy()
        self.last_move = move
        self._settling = command.final and small
        return ServoStep(move, command.stage)

    def _stand(self) -> ServoStep:
        """Nothing to act on: undo a move that lost the object, else hold still."""
        if self.last_move is not None and self.returns_in_row < self.config.returns:
            back = np.linalg.inv(self.last_move)
            self.last_move, self.returns_in_row = None, self.returns_in_row + 1
            self.controller.returned()
            return ServoStep(back, "return")
        self.last_move = None
        self.held += 1
        return ServoStep(IDENTITY.copy(), "lost" if self.held > self.config.hold_steps else "hold")

    def _end_check(self) -> tuple[float, float]:
        """The last look's agreement with the target image (``metrics.appearance_agreement``)
        and the learned stage's estimate of the turn left (deg; NaN where it cannot act or
        there is none), each NaN where its check is off."""
        config, current, target = self.config, self.current, self.target
        agreement = math.nan
        if config.agree_ncc > 0:
            agreement = appearance_agreement(current.rgb, current.mask, target.rgb, target.mask)
        turn = None
        if config.agree_turn_deg < 180:
            turn = self.controller.learned_turn_deg(current, target)
        return agreement, math.nan if turn is None else turn

    def _agrees(self, agreement: float, turn: float) -> bool:
        """Whether the object looks as in the target image, as a whole (NaN: not checked),
        and, short of a near-perfect agreement, the learned stage (NaN: none or it cannot
        act) finds no large turn left."""
        config = self.config
        if agreement < config.agree_ncc:
            return False
        if agreement >= config.sure_ncc:
            return True
        return not turn >= config.agree_turn_deg  # NaN: no second opinion


def load_servo(
    checkpoint: str | Path,
    segmenter: str | Path | None = None,
    config: ServoConfig = ServoConfig(),
    controller: str = "ours+vs",
    fine: str = DEFAULT_FINE,
    handover_deg: float = HANDOVER_DEG,
    handover_m: float = HANDOVER_M,
    near_start: bool = False,
) -> Servo:
    """The servo of a ``fit`` checkpoint (``controller``: ``ours+vs`` by default, or any learned
    one of ``controllers.CONTROLLERS``) with the ``fine`` stage after the hand-over
    (``handover_deg`` / ``handover_m``; ``near_start``: ``HybridController``'s); ``segmenter``:
    a ``fit -c sweeps/segment.yaml`` checkpoint that finds the object's masks where a look comes
    without one."""
    if controller.removesuffix("+vs") not in LEARNED_MODELS:
        raise ValueError(
            f"controller={controller!r}: load_servo needs a learned one "
            f"({', '.join(LEARNED_MODELS)}, each alone or +vs); build any other with "
            "make_controller and pass it to Servo"
        )
    stages = make_controller(
        controller, checkpoint, None, fine, handover_deg, handover_m, near_start=near_start
    )
    masks = None if segmenter is None else MaskPredictor.load(segmenter)
    learned = stages.coarse if isinstance(stages, HybridController) else stages
    if masks is not None and isinstance(learned, LearnedController) and learned.objects:
        masks.check_objects(learned.objects, f"the objects of the pose model {checkpoint}")
    return Servo(stages, masks, config)

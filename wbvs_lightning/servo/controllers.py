"""Servo controllers behind one interface: from the current and the target wrist view, a
``Command``: the camera pose (OpenCV, world frame) the controller estimates it should reach,
and the stage that made it. The loop moves a ``gain`` fraction of the way there. ``None``
means the controller cannot act (e.g. the object is not seen), which ends the episode as a
failure, not a crash.

Every controller sees the scene's one wrist camera; a learned one prepares the view as its
training renders were prepared (``PoseEstimator``).
"""

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..estimator import PoseEstimator
from ..models import AbsolutePoseModule, EquivariantModule, RPRModule
from ..recipe import PairConfig, RenderConfig, View
from ..runs import load_run
from ..views import light_medians, match_light_medians
from .fine import (
    FINE_STAGES,
    FeatureStage,
    FineStage,
    IBVSStage,
    TargetCache,
    object_distance,
)
from .metrics import pose_errors


@dataclass
class Command:
    """``T_world_cam`` ``(4, 4)``: where the controller's ``stage`` estimates the camera should
    go. ``final``: a small move here means the episode has converged (``False`` for a coarse
    step that a fine stage is to finish)."""

    T_world_cam: np.ndarray
    stage: str
    final: bool = True


class Controller:
    name = "controller"

    def reset(self) -> None:
        """Forget the last episode (called before each)."""

    def command(self, current: View, target: View) -> Command | None:
        raise NotImplementedError

    def unreachable(self, current: View, target: View) -> Command | None:
        """Another command after the last one proved unreachable (even backed off), or
        ``None`` to end the episode as ``ik_failed``."""
        return None

    def set_intrinsics(self, K: np.ndarray) -> None:
        """The ``(3, 3)`` camera matrix to believe from now on, of the camera's own resolution
        (the target image's; the loop sets it per episode; a perturbed episode's may be off
        the camera's)."""

    def returned(self) -> None:
        """The loop undid the last move (it lost the object): the camera is back where it
        was when that move was commanded."""

    def look_size(self) -> int | None:
        """The image size (px) the next current image needs to have, where this controller
        needs less than the camera's resolution; ``None``: the camera's own."""
        return None

    def learned_turn_deg(self, current: View, target: View) -> float | None:
        """The learned stage's estimate of the rotation (deg) between the two views' cameras,
        a second opinion on a fine stage's end; ``None`` where there is no learned stage or it
        cannot act on ``current``."""
        return None


def commanded_move(command: Command, current: View) -> tuple[float, float]:
    """The rotation (deg) and translation (m) from ``current``'s camera to the commanded one."""
    rotation, translation = pose_errors(
        torch.from_numpy(np.asarray(command.T_world_cam, np.float64))[None],
        torch.from_numpy(np.asarray(current.T_world_cam, np.float64))[None],
    )
    return math.degrees(float(rotation[0])), float(translation[0])


def view_intrinsics(K: np.ndarray | None, view: View, target: View) -> np.ndarray | None:
    """``K`` of ``target``'s resolution turned into ``view``'s, the same camera streaming fewer
    pixels: focal lengths and principal point scaled by the ratio of the image sizes (exact
    with pixel centres at ``+0.5``)."""
    if K is None or view.rgb.shape[:2] == target.rgb.shape[:2]:
        return K
    (height, width), (target_height, target_width) = view.rgb.shape[:2], target.rgb.shape[:2]
    return np.diag([width / target_width, height / target_height, 1.0]) @ K


class OracleController(Controller):
    """Ground truth: the target camera pose itself. The ceiling that IK and control allow."""

    name = "oracle"

    def command(self, current: View, target: View) -> Command | None:
        return Command(np.asarray(target.T_world_cam), "coarse")


def fine_command(stage: FineStage, pose: np.ndarray) -> Command:
    """A fine stage's move; it may end the episode unless the stage says it has not settled."""
    return Command(pose, "fine", final=stage.settled)


class StageController(Controller):
    """A fine stage alone (``ibvs``, ``features``, ``photometric``)."""

    def __init__(self, stage: FineStage) -> None:
        self.stage = stage
        self.name = stage.name

    def reset(self) -> None:
        self.stage.reset()

    def set_intrinsics(self, K: np.ndarray) -> None:
        self.stage.set_intrinsics(K)

    def command(self, current: View, target: View) -> Command | None:
        pose = self.stage.next_camera_pose(current, target)
        return None if pose is None else fine_command(self.stage, pose)


MIN_VISIBLE_SHARE = 0.2  # of the target's apparent size: less of the object is mostly hidden


def check_min_visible(min_visible: float) -> None:
    """``ValueError`` unless ``min_visible`` lies in ``[0, 1)``."""
    if not 0.0 <= min_visible < 1.0:
        raise ValueError(
            f"min_visible={min_visible} must lie in [0, 1): the learned stage does not act on a "
            "look that shows less than this share of the object's apparent size in the target "
            f"image (0: it always acts; default {MIN_VISIBLE_SHARE})"
        )


def apparent_size(view: View) -> float | None:
    """The object's share of ``view``'s image times its squared distance (m^2): the same from
    near or far for one viewpoint, so its ratio between two views is how much of the object
    one shows against the other; ``None`` without depth on the object."""
    distance = object_distance(view)
    return None if distance is None else float(view.mask.mean()) * distance**2


class LearnedController(Controller):
    """``ours``, ``rpr`` and ``abs``: a model estimates ``p`` between the current and the target
    image, prepared as its training views were (``PoseEstimator``: warped into the training
    camera, centred when the model was), which is turned into the next camera pose.

    It does not act (``None``) on a current view whose object's apparent size is under
    ``min_visible`` of the target's (``apparent_size``): one mostly hidden by something in
    front or out of the view, from which an estimate is a guess. The loop then goes back or
    holds still. Over the shipped and fresh episode files no start view shows less than 0.4
    of its target's.

    With centering, ``p`` is the rotation between the two virtual cameras; the object's centre
    is placed on the current virtual camera's axis at the object's measured depth
    (``centred_pose_to_transform``). With ``match_light`` each current image is first brought
    to the target image's light (``estimator.match_light``); with ``rolls`` > 1 its estimate is
    the mean over that many rolled copies of its centred view (``PoseEstimator``).
    """

    def __init__(
        self,
        model,
        render: RenderConfig,
        pair: PairConfig,
        name: str,
        K: np.ndarray | None = None,
        objects: list[str] | None = None,
        match_light: bool = True,
        rolls: int = 1,
        min_visible: float = MIN_VISIBLE_SHARE,
    ) -> None:
        check_min_visible(min_visible)
        self.estimator = PoseEstimator(model, render, pair, match_light=match_light, rolls=rolls)
        self.min_visible = min_visible
        self.objects = objects or []  # what the model was trained on (empty: not known)
        self.model, self.render, self.pair = self.estimator.model, render, pair
        self.name = name
        self.K = K
        self.prepared_target = TargetCache(self._target)
        self.target_light = TargetCache(lambda view: light_medians(view.rgb[None], view.mask[None]))
        self.target_size = TargetCache(apparent_size)

    def set_intrinsics(self, K: np.ndarray) -> None:
        if self.K is None or not np.array_equal(self.K, K):
            self.prepared_target = TargetCache(self._target)  # prepared with the old K
        self.K = np.asarray(K, dtype=np.float64)

    def _prepare(self, view: View, K: np.ndarray | None, rolls: int = 1) -> dict[str, torch.Tensor]:
        return self.estimator.prepare(view.rgb[None], view.mask[None], K, rolls)

    def _target(self, view: View) -> dict[str, torch.Tensor]:
        return self.estimator.embed(self._prepare(view, self.K))

    def check_camera(self, fov_deg: float) -> None:
        """The camera must see as the training renders did (the same field of view)."""
        if abs(fov_deg - self.render.fov_deg) > 1e-6:
            raise ValueError(
                f"the servo camera's fov_deg={fov_deg} differs from the {self.name} model's "
                f"training render.fov_deg={self.render.fov_deg}: use an episodes file whose "
                "scene has the training field of view"
            )

    def command(self, current: View, target: View) -> Command | None:
        distance = object_distance(current)  # None: no valid depth on the object (holes)
        target_size = self.target_size(target)
        if distance is None or target_size is None:
            return None
        if apparent_size(current) < self.min_visible * target_size:
            return None  # mostly hidden
        if self.estimator.match_light:
            rgb = match_light_medians(
                current.rgb[None], current.mask[None], self.target_light(target)
            )
            current = replace(current, rgb=rgb[0])
        src = self._prepare(current, view_intrinsics(self.K, current, target), self.estimator.rolls)
        tar = self.prepared_target(target)
        T_cur_tar = self.estimator.transform_over_rolls(
            src, tar, torch.tensor([distance], dtype=torch.float64)
        )[0]
        T_world_cam = torch.from_numpy(current.T_world_cam).double()
        return Command((T_world_cam @ T_cur_tar).float().numpy(), "coarse")

    def look_size(self) -> int:
        """The training renders' size: the model reduces every image to that camera."""
        return self.render.render_size

    def learned_turn_deg(self, current: View, target: View) -> float | None:
        command = self.command(current, target)
        return None if command is None else commanded_move(command, current)[0]


class HybridController(Controller):
    """``ours+vs`` / ``rpr+vs`` / ``abs+vs``: the learned coarse stage brings the camera near, a
    fine stage finishes. The coarse stage runs until its commanded move is below
    ``handover_deg`` and ``handover_m``, or stops shrinking (its larger part, in units of those
    thresholds, no smaller than the step before); from then on the fine stage acts whenever it
    can see enough, and a look on which it cannot falls back to one coarse step.

    The camera is *located* once a fine stage has acted on evidence of its own (the features
    stage's 3D-consistent matches), or a ``local`` one (photometric: a linearisation that holds
    only near the target) has acted where the coarse step was small (within ``FALLBACK_LIMIT``
    times the thresholds). Before then a local stage does not act on a look whose coarse step
    is larger: a hand-over that came from a stall far from the target leaves the coarse stage
    leading. Once located, a far coarse jump is a wrong estimate, and the arm holds still
    instead (``None``). A coarse move the loop undid (it lost the object: ``returned``) was a
    wrong estimate, and hands over too. Until the hand-over it asks for the coarse stage's
    image size (``look_size``); a hand-over decided on such a reduced look takes that look's
    coarse move, and the fine stage acts from the next look, at the camera's resolution.

    With ``near_start`` (an option, off by default) the first look of an episode is taken at
    the camera's resolution and shown to the fine stage first: where a stage acting on evidence
    of its own (not ``local``) answers a move within ``FALLBACK_LIMIT`` times the hand-over
    thresholds, the camera starts near the target and the fine stage takes over at once,
    located. A few degrees from a symmetric object's target the learned stage may answer any
    turn about its axis: a can 4.5 deg from its target was once thrown 98 deg off."""

    def __init__(
        self,
        coarse: LearnedController,
        fine: FineStage,
        handover_deg: float = 10.0,
        handover_m: float = 0.03,
        near_start: bool = False,
    ) -> None:
        self.coarse, self.fine = coarse, fine
        self.handover_deg, self.handover_m = handover_deg, handover_m
        self.near_start = near_start
        self.name = f"{coarse.name}+vs"
        self.reset()

    def reset(self) -> None:
        self.handed_over, self.located, self.last_move = False, False, np.inf
        self.first_look = self.near_start
        self.fine.reset()

    def set_intrinsics(self, K: np.ndarray) -> None:
        self.coarse.set_intrinsics(K)
        self.fine.set_intrinsics(K)

    def command(self, current: View, target: View) -> Command | None:
        if self.first_look:
            self.first_look = False
            near = self._near_start(current, target)
            if near is not None:
                return near
        if self.handed_over:
            return self._handed_over(current, target)
        coarse = self.coarse.command(current, target)
        if coarse is None:
            return None
        move = self._move(coarse, current)
        stalled, self.last_move = move >= self.last_move, move
        if move < 1 or stalled:
            self.handed_over = True
            if _reduced(current, target):  # the fine stage acts from the next, full image
                return Command(coarse.T_world_cam, "coarse", final=False)
            return self._handed_over(current, target, coarse)
        return Command(coarse.T_world_cam, "coarse", final=False)

    def _near_start(self, current: View, target: View) -> Command | None:
        """The fine stage's move where it acts on evidence and that move is within the
        fall-back limit (the hand-over, located); ``None`` otherwise, the fine stage's state
        forgotten."""
        if _reduced(current, target):
            return None
        fine = self._fine(current, target)
        near = fine is not None and self._move(fine, current) < FALLBACK_LIMIT
        if near and not self.fine.local:
            self.handed_over = self.located = True
            return fine
        self.fine.reset()
        return None

    def _fine(self, current: View, target: View) -> Command | None:
        pose = self.fine.next_camera_pose(current, target)
        return None if pose is None else fine_command(self.fine, pose)

    def _handed_over(
        self, current: View, target: View, coarse: Command | None = None
    ) -> Command | None:
        fine = self._fine(current, target)
        if fine is not None and (self.located or not self.fine.local):
            self.located = True
            return fine
        coarse = coarse or self.coarse.command(current, target)
        if coarse is None:
            return None
        if self._move(coarse, current) <= FALLBACK_LIMIT:
            self.located |= fine is not None
            return fine or Command(coarse.T_world_cam, "coarse", final=False)
        return None if self.located else Command(coarse.T_world_cam, "coarse", final=False)

    def returned(self) -> None:
        self.handed_over = True  # the coarse move that lost the object was a wrong estimate

    def look_size(self) -> int | None:
        """The coarse stage's size until the hand-over, then the camera's own for the fine
        stage (and for the first look, with ``near_start``)."""
        return None if self.handed_over or self.first_look else self.coarse.look_size()

    def learned_turn_deg(self, current: View, target: View) -> float | None:
        return self.coarse.learned_turn_deg(current, target)

    def _move(self, command: Command, current: View) -> float:
        """The commanded move in units of the hand-over thresholds: below 1 is small."""
        rotation_deg, translation_m = commanded_move(command, current)
        return max(rotation_deg / self.handover_deg, translation_m / self.handover_m)

    def unreachable(self, current: View, target: View) -> Command | None:
        """An unreachable coarse command is a wrong estimate (the target is reachable): the
        fine stage takes over, if it can see enough (after a reduced look, from the next, full
        one, the hand-over's coarse move included)."""
        if _reduced(current, target):  # a coarse move: stay, and look again with the full image
            self.handed_over = True
            return Command(current.T_world_cam, "coarse", final=False)
        if self.handed_over:
            return None
        self.handed_over = True
        return self._fine(current, target)


def _reduced(current: View, target: View) -> bool:
    """Whether ``current`` has fewer pixels than ``target`` (a coarse stage's look)."""
    return current.rgb.shape[0] < target.rgb.shape[0]


# a learned controller's name -> the LightningModule its checkpoint must hold
LEARNED_MODELS = {"ours": EquivariantModule, "rpr": RPRModule, "abs": AbsolutePoseModule}
# every controller: the learned ones, each alone and followed by a fine stage (``<kind>+vs``),
# the fine stages alone, and the ground truth
CONTROLLERS = (
    *LEARNED_MODELS,
    *(f"{kind}+vs" for kind in LEARNED_MODELS),
    *(name for name in FINE_STAGES if "+" not in name),
    "oracle",
)
DEFAULT_FINE = "features+photometric"
HANDOVER_DEG, HANDOVER_M = 10.0, 0.03
FALLBACK_LIMIT = 2.0  # the largest coarse fall-back after the hand-over, in hand-over units


def check_controller(kind: str, fine: str, handover_deg: float, handover_m: float) -> None:
    """``ValueError`` for a controller, fine stage or hand-over that cannot be built."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller={kind!r} must be one of {', '.join(CONTROLLERS)}")
    if fine not in FINE_STAGES:
        raise ValueError(f"fine={fine!r} must be one of {', '.join(FINE_STAGES)}")
    if not (handover_deg > 0 and handover_m > 0):
        raise ValueError(
            f"handover_deg={handover_deg}, handover_m={handover_m}: both must be > 0 (the "
            f"defaults: {HANDOVER_DEG}, {HANDOVER_M})"
        )


def make_controller(
    kind: str,
    checkpoint: str | Path | None = None,
    K: np.ndarray | None = None,
    fine: str = DEFAULT_FINE,
    handover_deg: float = HANDOVER_DEG,
    handover_m: float = HANDOVER_M,
    match_light: bool = True,
    rolls: int = 1,
    min_visible: float = MIN_VISIBLE_SHARE,
    near_start: bool = False,
) -> Controller:
    """``oracle``; a fine stage alone (``ibvs``, ``features``, ``photometric``; they need the
    camera's ``K``); ``ours`` / ``rpr`` / ``abs`` from a checkpoint of the matching model kind
    (equivariant, relative or absolute pose regression); or the hybrids ``<kind>+vs``, that
    model followed by the ``fine`` stage. ``match_light``, ``rolls`` and ``min_visible``: the
    learned stage's (see ``LearnedController``); ``near_start``: the hybrid's
    (``HybridController``)."""
    check_controller(kind, fine, handover_deg, handover_m)
    if kind == "oracle":
        return OracleController()
    if kind in FINE_STAGES:
        return StageController(FINE_STAGES[kind](K))
    learned = kind.removesuffix("+vs")
    if checkpoint is None:
        raise ValueError(f"controller {kind} needs --ckpt (a checkpoint of a fit run)")
    run = load_run(checkpoint)
    model, render, pair = run.model, run.render, run.pair
    expected = LEARNED_MODELS[learned]
    if not isinstance(model, expected):
        found = type(model).__name__
        raise ValueError(
            f"{checkpoint} holds a {found}; controller {kind} needs {expected.__name__}"
        )
    controller = LearnedController(
        model, render, pair, learned, K, run.objects, match_light, rolls, min_visible
    )
    if kind == learned:
        return controller
    fine_stage = FINE_STAGES[fine](K)
    return HybridController(controller, fine_stage, handover_deg, handover_m, near_start)


__all__ = [
    "CONTROLLERS",
    "Command",
    "Controller",
    "FeatureStage",
    "HybridController",
    "IBVSStage",
    "LearnedController",
    "OracleController",
    "StageController",
    "make_controller",
]

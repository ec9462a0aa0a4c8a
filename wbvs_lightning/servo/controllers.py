"""Servo controllers behind one interface: from the current and the target wrist view, a
``Command``: the camera pose (OpenCV, world frame) the controller estimates it should reach,
and the stage that made it. The loop moves a ``gain`` fraction of the way there. ``None``
means the controller cannot act (e.g. the object is not seen), which ends the episode as a
failure, not a crash.

Every controller sees the scene's one wrist camera; a learned one reduces the view to its
own training input (``reduce_view``), as its training renders were reduced.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..data.pairs import PairConfig, prepare_views
from ..geometry import pose7_to_transform, quaternion_to_matrix, rotation_translation_to_transform
from ..sim.scene import RenderConfig, View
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

    def command(self, current: View, target: View) -> Command | None:
        pose = self.stage.next_camera_pose(current, target)
        return None if pose is None else fine_command(self.stage, pose)


def reduce_view(view: View, size: int) -> View:
    """The view area-averaged to ``size`` px (mask: more than half covered; depth: nearest)."""
    import cv2

    if view.rgb.shape[0] == size:
        return view
    shape = (size, size)
    rgb = cv2.resize(view.rgb, shape, interpolation=cv2.INTER_AREA)
    mask = cv2.resize(view.mask.astype(np.float32), shape, interpolation=cv2.INTER_AREA) > 0.5
    depth = cv2.resize(view.depth, shape, interpolation=cv2.INTER_NEAREST)
    return View(rgb, mask, depth, view.T_world_cam)


class LearnedController(Controller):
    """``ours``, ``rpr`` and ``abs``: a model estimates ``p`` between the current and the target
    image (reduced to the training render size, then centred as in training when the model was),
    which is turned into the next camera pose.

    With centering, ``p`` is the rotation between the two virtual cameras. The object's centre
    is placed on the current virtual camera's axis at the object's measured depth, the target
    virtual camera is that rotation away, at the depth implied by the two centering zooms, and
    the target image's own centering rotation is undone to get the real camera.
    """

    def __init__(self, model, render: RenderConfig, pair: PairConfig, name: str) -> None:
        self.model = model.eval()
        self.render = render
        self.pair = pair
        self.name = name
        self.prepared_target = TargetCache(self._target)

    def _prepare(self, view: View) -> dict[str, torch.Tensor]:
        small = reduce_view(view, self.render.render_size)
        prepared = prepare_views(
            small.rgb[None],
            small.mask[None],
            np.eye(4, dtype=np.float32)[None],
            self.render,
            self.pair,
        )
        device = next(self.model.parameters()).device
        return {key: value[0].to(device) for key, value in prepared.items()}

    def _target(self, view: View) -> dict[str, torch.Tensor]:
        """The prepared target and, for a model that embeds images one by one, its features."""
        prepared = self._prepare(view)
        if hasattr(self.model, "pose_from_features"):
            with torch.no_grad():
                prepared["features"] = self.model.features(prepared["image"][None])
        return prepared

    def check_camera(self, fov_deg: float) -> None:
        """The camera must see as the training renders did (the same field of view)."""
        if abs(fov_deg - self.render.fov_deg) > 1e-6:
            raise ValueError(
                f"the servo camera's fov_deg={fov_deg} differs from the {self.name} model's "
                f"training render.fov_deg={self.render.fov_deg}: use an episodes file whose "
                "scene has the training field of view"
            )

    def relative_pose(self, current: View, target: View) -> tuple[torch.Tensor, dict, dict] | None:
        """The model's ``p`` ``(7,)`` float64 of the current to the target image, and the two
        prepared views (``prepare_views``, on the CPU); ``None`` if the object is not seen in
        either view. Only the images reach the model, so no pair labels are made."""
        if not current.mask.any() or not target.mask.any():
            return None
        src, tar = self._prepare(current), self.prepared_target(target)
        with torch.no_grad():
            if "features" in tar:
                features = self.model.features(src["image"][None])
                pose = self.model.pose_from_features(features, tar["features"])
            else:
                batch = {"image_src": src["image"][None], "image_tar": tar["image"][None]}
                pose = self.model.predict_pose(batch)

        def on_cpu(view: dict) -> dict:
            return {key: value.cpu() for key, value in view.items() if key != "features"}

        return pose[0].double().cpu(), on_cpu(src), on_cpu(tar)

    def command(self, current: View, target: View) -> Command | None:
        found = self.relative_pose(current, target)
        if found is None:
            return None
        pose, src, tar = found
        T_world_cam = torch.from_numpy(current.T_world_cam).double()
        if not self.pair.centering:
            return Command((T_world_cam @ pose7_to_transform(pose)).float().numpy(), "coarse")
        distance = object_distance(current)
        R_world_virtual = T_world_cam[:3, :3] @ src["centering"].double().T
        center = T_world_cam[:3, 3] + R_world_virtual[:, 2] * distance
        R_world_virtual_target = R_world_virtual @ quaternion_to_matrix(pose[3:])
        target_distance = distance * float(tar["scale"] / src["scale"])
        position = center - R_world_virtual_target[:, 2] * target_distance
        T_world_virtual_target = rotation_translation_to_transform(R_world_virtual_target, position)
        undo_centering = rotation_translation_to_transform(
            tar["centering"].double(), torch.zeros(3)
        )
        return Command((T_world_virtual_target @ undo_centering).float().numpy(), "coarse")


class HybridController(Controller):
    """``ours+vs`` / ``rpr+vs`` / ``abs+vs``: the learned coarse stage brings the camera near, a
    fine stage finishes. The coarse stage runs until its commanded move is below
    ``handover_deg`` and ``handover_m``, or stops shrinking (its larger part, in units of those
    thresholds, no smaller than the step before); from then on the fine stage acts whenever it
    can see enough, and a look on which it cannot falls back to one coarse step."""

    def __init__(
        self,
        coarse: LearnedController,
        fine: FineStage,
        handover_deg: float = 10.0,
        handover_m: float = 0.03,
    ) -> None:
        self.coarse, self.fine = coarse, fine
        self.handover_deg, self.handover_m = handover_deg, handover_m
        self.name = f"{coarse.name}+vs"
        self.reset()

    def reset(self) -> None:
        self.handed_over, self.last_move = False, np.inf
        self.fine.reset()

    def _fine(self, current: View, target: View) -> Command | None:
        pose = self.fine.next_camera_pose(current, target)
        return None if pose is None else fine_command(self.fine, pose)

    def command(self, current: View, target: View) -> Command | None:
        if self.handed_over and (fine := self._fine(current, target)) is not None:
            return fine
        coarse = self.coarse.command(current, target)
        if coarse is None or self.handed_over:
            return None if coarse is None else Command(coarse.T_world_cam, "coarse", final=False)
        rotation, translation = pose_errors(
            torch.from_numpy(np.asarray(coarse.T_world_cam, np.float64))[None],
            torch.from_numpy(np.asarray(current.T_world_cam, np.float64))[None],
        )
        # the move in units of the hand-over thresholds: below 1 is small
        move = max(
            float(np.degrees(float(rotation[0]))) / self.handover_deg,
            float(translation[0]) / self.handover_m,
        )
        stalled, self.last_move = move >= self.last_move, move
        if move < 1 or stalled:
            self.handed_over = True
            if (fine := self._fine(current, target)) is not None:
                return fine
        return Command(coarse.T_world_cam, "coarse", final=False)

    def unreachable(self, current: View, target: View) -> Command | None:
        """An unreachable coarse command is a wrong estimate (the target is reachable): the
        fine stage takes over, if it can see enough."""
        if self.handed_over:
            return None
        self.handed_over = True
        return self._fine(current, target)


CONTROLLERS = (
    "ours",
    "rpr",
    "abs",
    "ours+vs",
    "rpr+vs",
    "abs+vs",
    "ibvs",
    "features",
    "photometric",
    "oracle",
)
DEFAULT_FINE = "features"


def make_controller(
    kind: str,
    checkpoint: str | Path | None = None,
    K: np.ndarray | None = None,
    fine: str = DEFAULT_FINE,
    handover_deg: float = 10.0,
    handover_m: float = 0.03,
) -> Controller:
    """``oracle``; a fine stage alone (``ibvs``, ``features``, ``photometric``; they need the
    camera's ``K``); ``ours`` / ``rpr`` / ``abs`` from a checkpoint of the matching model kind
    (equivariant, relative or absolute pose regression); or the hybrids ``<kind>+vs``, that
    model followed by the ``fine`` stage."""
    from ..models import AbsolutePoseModule, EquivariantModule, RPRModule
    from ..runs import load_run

    if kind not in CONTROLLERS:
        raise ValueError(f"controller={kind!r} must be one of {', '.join(CONTROLLERS)}")
    if fine not in FINE_STAGES:
        raise ValueError(f"fine={fine!r} must be one of {', '.join(FINE_STAGES)}")
    if kind == "oracle":
        return OracleController()
    if kind in FINE_STAGES:
        return StageController(FINE_STAGES[kind](K))
    learned = kind.removesuffix("+vs")
    if checkpoint is None:
        raise ValueError(f"controller {kind} needs --ckpt (a checkpoint of a fit run)")
    run = load_run(checkpoint)
    model, render, pair = run.model, run.render, run.pair
    expected = {"ours": EquivariantModule, "rpr": RPRModule, "abs": AbsolutePoseModule}[learned]
    if not isinstance(model, expected):
        found = type(model).__name__
        raise ValueError(
            f"{checkpoint} holds a {found}; controller {kind} needs {expected.__name__}"
        )
    controller = LearnedController(model, render, pair, learned)
    if kind == learned:
        return controller
    return HybridController(controller, FINE_STAGES[fine](K), handover_deg, handover_m)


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
    "reduce_view",
]

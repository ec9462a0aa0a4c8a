"""Servo controllers behind one interface: from the current and the target wrist view, the
camera pose (OpenCV, world frame) to move to next. ``None`` means the controller cannot act
(e.g. the object is not seen), which ends the episode as a failure, not a crash."""

from pathlib import Path

import numpy as np
import torch

from ..data.pairs import PairConfig, views_to_pair
from ..geometry import (
    axis_angle_to_matrix,
    pose7_to_transform,
    quaternion_to_matrix,
    rotation_translation_to_transform,
)
from ..sim.scene import RenderConfig, View


class Controller:
    name = "controller"
    single_step = False  # whether one move should already reach the target

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        raise NotImplementedError


class OracleController(Controller):
    """Ground truth: the target camera pose itself. The ceiling that IK and control allow."""

    name = "oracle"
    single_step = True

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        return np.asarray(target.T_world_cam)


def object_distance(view: View) -> float | None:
    """Median depth (m) of the visible object, or ``None`` if it is not seen."""
    if not view.mask.any():
        return None
    return float(np.median(view.depth[view.mask]))


class LearnedController(Controller):
    """``ours`` and ``rpr``: a model estimates ``p`` between the current and the target image
    (centred as in training when the model was), which is turned into the next camera pose.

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

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        distance = object_distance(current)
        if distance is None or not target.mask.any():
            return None
        anonymous_target = View(target.rgb, target.mask, target.depth, np.eye(4, dtype=np.float32))
        sample = views_to_pair(current, anonymous_target, 0, self.render, self.pair)
        batch = {key: value[None] for key, value in sample.items()}
        with torch.no_grad():
            pose = self.model.predict_pose(batch)[0].double()
        T_world_cam = torch.from_numpy(current.T_world_cam).double()
        if not self.pair.centering:
            return (T_world_cam @ pose7_to_transform(pose)).float().numpy()
        R_world_virtual = T_world_cam[:3, :3] @ sample["centering_src"].double().T
        center = T_world_cam[:3, 3] + R_world_virtual[:, 2] * distance
        R_world_virtual_target = R_world_virtual @ quaternion_to_matrix(pose[3:])
        target_distance = distance * float(sample["scale_tar"] / sample["scale_src"])
        position = center - R_world_virtual_target[:, 2] * target_distance
        T_world_virtual_target = rotation_translation_to_transform(R_world_virtual_target, position)
        undo_centering = rotation_translation_to_transform(
            sample["centering_tar"].double(), torch.zeros(3)
        )
        return (T_world_virtual_target @ undo_centering).float().numpy()


def load_model_from_run(checkpoint: str | Path):
    """The LightningModule of a finished run, rebuilt from the run's saved ``config.yaml`` (beside
    ``checkpoints/``) and loaded with the checkpoint's weights; also returns its data config."""
    from ..cli import lightning_cli

    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise FileNotFoundError(f"checkpoint {checkpoint} not found")
    config = checkpoint.parent.parent / "config.yaml"
    if not config.is_file():
        raise FileNotFoundError(
            f"{config} not found: pass a checkpoint inside a run folder made by fit"
        )
    import yaml

    settings = yaml.safe_load(config.read_text())
    for key in ("ckpt_path", "weights_only"):  # options of the fit subcommand, not of the model
        settings.pop(key, None)
    settings["trainer"]["logger"] = False
    settings["trainer"]["callbacks"] = []
    cli = lightning_cli(settings, run=False)
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    cli.model.load_state_dict(state["state_dict"])
    return cli.model, cli.datamodule.render, cli.datamodule.pair


CONTROLLERS = ("ours", "rpr", "ibvs", "oracle")


def make_controller(
    kind: str, checkpoint: str | Path | None = None, K: np.ndarray | None = None
) -> Controller:
    """``oracle``, ``ibvs`` (needs the camera's ``K``), or ``ours`` / ``rpr`` from a checkpoint
    of the matching model kind."""
    from ..models import EquivariantModule, RPRModule

    if kind not in CONTROLLERS:
        raise ValueError(f"controller={kind!r} must be one of {', '.join(CONTROLLERS)}")
    if kind == "oracle":
        return OracleController()
    if kind == "ibvs":
        return IBVSController(K)
    if checkpoint is None:
        raise ValueError(f"controller {kind} needs --ckpt")
    model, render, pair = load_model_from_run(checkpoint)
    expected = EquivariantModule if kind == "ours" else RPRModule
    if not isinstance(model, expected):
        found = type(model).__name__
        raise ValueError(
            f"{checkpoint} holds a {found}; controller {kind} needs {expected.__name__}"
        )
    return LearnedController(model, render, pair, kind)


class IBVSController(Controller):
    """Image-based visual servoing (Chaumette and Hutchinson 2006): SIFT matches between the
    current and the target image on the object, filtered by a RANSAC homography, drive the
    camera with ``v = -gain L^+ e`` (the interaction matrix ``L`` at a constant depth, the
    object's median depth in the current view); the twist is applied for one unit of time."""

    name = "ibvs"

    def __init__(self, K: np.ndarray, gain: float = 0.5, min_matches: int = 6) -> None:
        import cv2

        self.K = np.asarray(K, dtype=np.float64)
        self.gain = gain
        self.min_matches = min_matches
        self.sift = cv2.SIFT_create()
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)

    def _features(self, view: View):
        import cv2

        gray = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2GRAY)
        mask = cv2.dilate(view.mask.astype(np.uint8) * 255, np.ones((5, 5), np.uint8))
        return self.sift.detectAndCompute(gray, mask)

    def matches(self, current: View, target: View) -> tuple[np.ndarray, np.ndarray] | None:
        """Inlier pixel pairs ``(N, 2)`` current, target; ``None`` if too few."""
        import cv2

        keys_current, desc_current = self._features(current)
        keys_target, desc_target = self._features(target)
        if (
            desc_current is None
            or desc_target is None
            or len(keys_current) < 2
            or len(keys_target) < 2
        ):
            return None
        pairs = [
            m
            for m, n in (
                p for p in self.matcher.knnMatch(desc_current, desc_target, k=2) if len(p) == 2
            )
            if m.distance < 0.75 * n.distance
        ]
        if len(pairs) < self.min_matches:
            return None
        points_current = np.float32([keys_current[m.queryIdx].pt for m in pairs])
        points_target = np.float32([keys_target[m.trainIdx].pt for m in pairs])
        _, inliers = cv2.findHomography(points_current, points_target, cv2.RANSAC, 3.0)
        if inliers is None or inliers.sum() < self.min_matches:
            return None
        keep = inliers.ravel().astype(bool)
        # OpenCV keypoints sit on integer pixel centres; the package's pixel centres are at +0.5
        return points_current[keep] + 0.5, points_target[keep] + 0.5

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        depth = object_distance(current)
        found = self.matches(current, target)
        if depth is None or found is None:
            return None
        focal, center = self.K[0, 0], self.K[:2, 2]
        x, y = ((found[0] - center) / focal).T
        error = ((found[0] - found[1]) / focal).reshape(-1)
        zero, inverse_depth = np.zeros_like(x), np.full_like(x, 1.0 / depth)
        rows_x = np.stack([-inverse_depth, zero, x * inverse_depth, x * y, -(1 + x * x), y], -1)
        rows_y = np.stack([zero, -inverse_depth, y * inverse_depth, 1 + y * y, -x * y, -x], -1)
        interaction = np.stack([rows_x, rows_y], 1).reshape(-1, 6)
        velocity = -self.gain * np.linalg.pinv(interaction) @ error
        rotation = axis_angle_to_matrix(torch.from_numpy(velocity[3:]).double())
        step = rotation_translation_to_transform(rotation, torch.from_numpy(velocity[:3]).double())
        return (torch.from_numpy(current.T_world_cam).double() @ step).float().numpy()

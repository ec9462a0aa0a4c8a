"""The closed servo loop: look, estimate, move by IK (backing off where unreachable), repeat."""

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from ..geometry import transform_interpolate, transform_interpolate_geodesic, transform_points
from ..masks import MaskPredictor
from ..recipe import View
from ..sim.assets import ObjectAsset
from ..sim.robot import PandaKinematics, PandaScene
from .controllers import Command, Controller
from .episodes import Episode
from .metrics import add_metric, add_s_metric, pose_errors, strict_success


@dataclass(frozen=True)
class LoopConfig:
    """Loop settings. ``coarse_gain`` / ``fine_gain``: the fraction of each stage's estimated
    move taken per step. An unreachable step is retried at each fraction of ``backoff`` (along
    the screw motion, then the geodesic, from the current camera pose to the command); where none
    is, the arm moves to the reachable pose nearest the command if that closes at least
    ``min_progress`` of the distance to it (``None``: the episode ends ``ik_failed``). A stage
    whose command is ``final`` ends the episode once its estimated move is below
    ``stop_translation_m`` and ``stop_rotation_deg``. Where the controller cannot act (the
    object hidden, e.g. by something passing in front), the arm holds still and looks again,
    up to ``hold_steps`` looks in a row (each a step), before the episode ends
    ``lost_object``. Where it cannot act just after a move (the move took the object out of
    view: a wrong estimate), the arm first returns to the joints that move started from and
    takes the next move at half the length, up to ``returns`` times in a row (each a step).
    With ``reduced_looks``, a current image that only a learned coarse stage reads is taken at
    that stage's own resolution (``Controller.look_size``: its training renders' size) where
    that is below the camera's, as a camera's lower-resolution mode; the target image and
    every other current image have the camera's resolution."""

    max_steps: int = 30
    coarse_gain: float = 1.0
    fine_gain: float = 1.0
    backoff: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    min_progress: float | None = 0.2
    stop_translation_m: float = 0.002
    stop_rotation_deg: float = 0.3
    hold_steps: int = 5
    returns: int = 2
    reduced_looks: bool = True

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1")
        for key in ("coarse_gain", "fine_gain"):
            if not 0 < getattr(self, key) <= 1:
                raise ValueError(f"{key}={getattr(self, key)} must lie in (0, 1]")
        if not self.backoff or any(not 0 < f <= 1 for f in self.backoff):
            raise ValueError(f"backoff={self.backoff} must be fractions in (0, 1]")
        if self.min_progress is not None and not 0 < self.min_progress <= 1:
            raise ValueError(f"min_progress={self.min_progress} must lie in (0, 1], or be None")
        if self.stop_translation_m <= 0 or self.stop_rotation_deg <= 0:
            raise ValueError("stop_translation_m and stop_rotation_deg must be positive")
        if self.hold_steps < 0:
            raise ValueError(f"hold_steps={self.hold_steps} must be >= 0")
        if self.returns < 0:
            raise ValueError(f"returns={self.returns} must be >= 0")

    def gain(self, stage: str) -> float:
        return self.fine_gain if stage == "fine" else self.coarse_gain

    def scaled(self, current: View, command: Command) -> np.ndarray:
        """The pose ``gain`` of the way from the current camera to the command."""
        if self.gain(command.stage) == 1:
            return np.asarray(command.T_world_cam, np.float64)
        return transform_interpolate(
            torch.from_numpy(np.asarray(current.T_world_cam, np.float64)),
            torch.from_numpy(np.asarray(command.T_world_cam, np.float64)),
            torch.tensor(self.gain(command.stage), dtype=torch.float64),
        ).numpy()


DEFAULT_LOOP = LoopConfig()
MASK_SOURCES = ("simulator", "predicted", "predicted-current")


@dataclass
class PredictedMasks:
    """A segmenter's masks in place of the simulator's, as on a real camera: on every current
    image, and on the target image unless ``keep_target`` (its mask then stays the one given,
    as a user would draw it once for the one target image)."""

    predictor: MaskPredictor
    keep_target: bool = False

    @classmethod
    def of(cls, source: str, segmenter: str | None) -> "PredictedMasks | None":
        """The masks of ``source`` (one of ``MASK_SOURCES``; ``simulator``: ``None``)."""
        if source not in MASK_SOURCES:
            raise ValueError(f"masks={source!r} must be one of {', '.join(MASK_SOURCES)}")
        if source == "simulator":
            if segmenter is not None:
                raise ValueError(
                    "--segmenter is given but --masks is simulator: add --masks predicted"
                )
            return None
        if segmenter is None:
            raise ValueError(
                f"masks={source} needs --segmenter, a checkpoint of fit -c sweeps/segment.yaml"
            )
        return cls(MaskPredictor.load(segmenter), keep_target=source == "predicted-current")

    @property
    def source(self) -> str:
        return "predicted-current" if self.keep_target else "predicted"

    def apply(self, view: View, object_id: str) -> View:
        return replace(view, mask=self.predictor.mask(view.rgb, object_id))


@dataclass
class EpisodeResult:
    episode_id: int
    object_id: str
    controller: str
    status: str  # converged | max_steps | ik_failed | lost_object
    steps: int
    add: float  # metres, at the pose where the episode ended (failures included)
    add_s: float  # metres, the symmetric ADD (nearest model point)
    rotation_error_deg: float
    translation_error_m: float
    baseline_deg: float
    perturbations: str  # the episode's perturbation kinds joined by +, or none
    start_add: float  # metres, ADD of the start pose
    start_translation_m: float  # metres between the start and the target camera
    target_distance_m: float  # metres from the target camera to the object's centre
    stages: str  # one letter per step: C coarse, F fine, H held still (nothing to act on),
    # R returned to where a move that lost the object started
    backoffs: int  # steps taken at less than the full commanded move
    render_ms: float  # summed over the steps' renders (after each move)
    estimate_ms: float  # summed over the steps' controller calls
    coarse_estimate_ms: float  # the part of estimate_ms on coarse steps
    ik_ms: float  # summed over the steps' IK solves (back-offs included)
    segment_ms: float  # summed over the current images' segmentation (0: the simulator's masks)
    views: list[View] = field(default_factory=list, repr=False)
    step_adds: list[float] = field(default_factory=list, repr=False)  # per view after target

    @property
    def strict_success(self) -> bool:
        return strict_success(self.translation_error_m, self.rotation_error_deg)


ROTATION_WEIGHT_M = 0.1  # a radian of camera rotation weighs as 10 cm in pose distances
ESCALATED_RETRIES = 8  # times the solver's usual random restarts, before giving a move up


def pose_distance(T_world_a: np.ndarray, T_world_b: np.ndarray) -> float:
    """Translation (m) plus ``ROTATION_WEIGHT_M`` times rotation (rad) between two poses."""
    rotation, translation = pose_errors(
        torch.from_numpy(np.asarray(T_world_a, np.float64))[None],
        torch.from_numpy(np.asarray(T_world_b, np.float64))[None],
    )
    return float(translation[0]) + ROTATION_WEIGHT_M * float(rotation[0])


def reach(
    kinematics: PandaKinematics,
    T_world_cam: np.ndarray,
    T_world_desired: np.ndarray,
    q: np.ndarray,
    backoff: tuple[float, ...],
    min_progress: float | None,
) -> tuple[np.ndarray, float] | None:
    """Joint angles for the largest reachable fraction of ``backoff`` of the move from
    ``T_world_cam`` to ``T_world_desired``, and that fraction; ``None`` if none is reachable.
    Each fraction is tried along the screw motion (an arc about the point the move turns
    about), then along the SE(3) geodesic (slerp and a straight line), which stays between the
    two poses where the arc swings out of reach. The full move is tried by local IK from ``q``;
    failing that, every candidate at once from ``q`` and the kinematics' random restarts; then
    the largest from ``ESCALATED_RETRIES`` times as many restarts. With ``min_progress``, a
    move of which no fraction is reachable ends at the pose nearest the command that local IK
    reaches from ``q``, if that closes at least ``min_progress`` of the ``pose_distance`` to
    the command (the fraction returned is the share closed)."""
    start = torch.from_numpy(np.asarray(T_world_cam, dtype=np.float64))
    goal = torch.from_numpy(np.asarray(T_world_desired, dtype=np.float64))
    paths = (transform_interpolate, transform_interpolate_geodesic)  # the same at fraction 1

    def pose_at(fraction: float, path) -> np.ndarray:
        if fraction == 1:
            return goal.numpy()
        return path(start, goal, torch.tensor(fraction, dtype=torch.float64)).numpy()

    largest = max(backoff)
    solution, reached = kinematics.solve_camera_local(pose_at(largest, paths[0]), q)
    if reached:
        return solution, largest
    candidates = [
        (fraction, path)
        for fraction in sorted(backoff, reverse=True)
        for path in paths
        if fraction < 1 or path is paths[0]
    ]
    fractions = [fraction for fraction, _ in candidates]
    poses = np.stack([pose_at(fraction, path) for fraction, path in candidates])
    solutions, reached = kinematics.solve_camera_restarting(poses, q)
    if not reached.any():
        retries = ESCALATED_RETRIES * kinematics.retries
        solutions, reached = kinematics.solve_camera_restarting(poses[:1], q, retries)
    if reached.any():
        index = int(np.argmax(reached))  # the largest fraction reached
        return solutions[index], fractions[index]
    if min_progress is None:
        return None
    nearest, _ = kinematics.solve_camera_local(np.asarray(T_world_desired, np.float64), q)
    remaining = pose_distance(kinematics.camera_pose(nearest), T_world_desired)
    progress = 1 - remaining / max(pose_distance(T_world_cam, T_world_desired), 1e-12)
    return (nearest, progress) if progress >= min_progress else None


def run_episode(
    episode: Episode,
    asset: ObjectAsset,
    scene: PandaScene,
    kinematics: PandaKinematics,
    controller: Controller,
    config: LoopConfig = LoopConfig(),
    masks: PredictedMasks | None = None,
) -> EpisodeResult:
    """Run one episode from its start joints; stops on a small final move, a lost object, an
    unreachable move (even backed off) or after ``config.max_steps`` steps. The episode's
    perturbation is staged in ``scene`` (current image ``k`` rendered as step ``k``) and its
    intrinsics error given to the controller, which otherwise gets the camera's ``K``. With
    ``masks``, the controller sees the segmenter's masks instead of the simulator's."""
    scene.stage(episode.perturbation)
    K = scene.config.K.double().numpy()
    intrinsics = episode.perturbation.intrinsics if episode.perturbation else None
    controller.set_intrinsics(
        K if intrinsics is None else intrinsics.apply(K, scene.config.image_size)
    )
    timing = {"render": 0.0, "estimate": 0.0, "coarse": 0.0, "ik": 0.0, "segment": 0.0}

    def segmented(view: View, target: bool = False) -> View:
        if masks is None or (target and masks.keep_target):
            return view
        return masks.apply(view, episode.object_id)

    def look_size() -> int | None:
        size = controller.look_size() if config.reduced_looks else None
        return size if size is not None and size < scene.config.image_size else None

    controller.reset()
    target = segmented(scene.render(np.asarray(episode.q_target)), target=True)
    q = np.asarray(episode.q_start, dtype=np.float64)
    current = segmented(scene.render(q, 0, look_size()))
    points = transform_points(
        torch.from_numpy(scene.T_world_object), torch.from_numpy(asset.points)
    )
    goal = torch.from_numpy(target.T_world_cam)[None]

    def add_of(view: View) -> float:
        return float(add_metric(torch.from_numpy(view.T_world_cam)[None], goal, points)[0])

    def solve(command: Command) -> tuple[np.ndarray, float] | None:
        started = time.perf_counter()
        desired = config.scaled(current, command)
        if returned:  # each return halves the move
            desired = transform_interpolate(
                torch.from_numpy(np.asarray(current.T_world_cam, np.float64)),
                torch.from_numpy(desired),
                torch.tensor(0.5**returned, dtype=torch.float64),
            ).numpy()
        found = reach(
            kinematics,
            current.T_world_cam,
            desired,
            q,
            config.backoff,
            config.min_progress,
        )
        timing["ik"] += time.perf_counter() - started
        return found

    views, step_adds = [target, current], [add_of(current)]
    status, stages, backoffs, held = "max_steps", "", 0, 0
    moved_from, returned = None, 0  # the joints the last move started from; returns in a row

    def look() -> View:
        started = time.perf_counter()
        view = scene.render(q, len(views) - 1, look_size())
        timing["render"] += time.perf_counter() - started
        started = time.perf_counter()
        view = segmented(view)
        timing["segment"] += time.perf_counter() - started
        views.append(view)
        step_adds.append(add_of(view))
        return view

    for _ in range(config.max_steps):
        started = time.perf_counter()
        command = controller.command(current, target)
        elapsed = time.perf_counter() - started
        timing["estimate"] += elapsed
        if command is None and moved_from is not None and returned < config.returns:
            q, moved_from, returned = moved_from, None, returned + 1
            controller.returned()
            stages += "R"
            current = look()
            continue
        if command is None:
            moved_from = None
            held += 1
            if held > config.hold_steps:
                status = "lost_object"
                break
            stages += "H"
            current = look()
            continue
        held = 0
        if not stages.endswith("R"):
            returned = 0  # the last move kept the object in view: a full move again
        stages += "F" if command.stage == "fine" else "C"
        timing["coarse"] += elapsed if command.stage == "coarse" else 0.0
        reached = solve(command)
        if reached is None:
            started = time.perf_counter()
            command = controller.unreachable(current, target)
            timing["estimate"] += time.perf_counter() - started
            if command is not None:
                stages = stages[:-1] + ("F" if command.stage == "fine" else "C")
                reached = solve(command)
        if reached is None:
            status = "ik_failed"
            break
        rotation, translation = pose_errors(
            torch.from_numpy(np.asarray(command.T_world_cam, np.float64))[None],
            torch.from_numpy(np.asarray(current.T_world_cam, np.float64))[None],
        )
        moved_from = q
        q, fraction = reached
        backoffs += fraction < 1
        current = look()
        small = (
            float(translation[0]) < config.stop_translation_m
            and math.degrees(float(rotation[0])) < config.stop_rotation_deg
        )
        if command.final and small and fraction == 1:
            status = "converged"
            break
    else:
        status = "lost_object" if held else status
    final = torch.from_numpy(current.T_world_cam)[None]
    rotation, translation = pose_errors(final, goal)
    start = torch.from_numpy(views[1].T_world_cam)[None]
    centre = scene.T_world_object[:3, :3] @ asset.center + scene.T_world_object[:3, 3]
    return EpisodeResult(
        episode_id=episode.id,
        object_id=episode.object_id,
        controller=controller.name,
        status=status,
        steps=len(stages),
        add=step_adds[-1],
        add_s=float(add_s_metric(final, goal, points)[0]),
        rotation_error_deg=math.degrees(float(rotation[0])),
        translation_error_m=float(translation[0]),
        baseline_deg=episode.baseline_deg,
        perturbations=episode.kinds,
        start_add=step_adds[0],
        start_translation_m=float(pose_errors(start, goal)[1][0]),
        target_distance_m=float(np.linalg.norm(target.T_world_cam[:3, 3] - centre)),
        stages=stages,
        backoffs=int(backoffs),
        render_ms=1000 * timing["render"],
        estimate_ms=1000 * timing["estimate"],
        coarse_estimate_ms=1000 * timing["coarse"],
        ik_ms=1000 * timing["ik"],
        segment_ms=1000 * timing["segment"],
        views=views,
        step_adds=step_adds,
    )

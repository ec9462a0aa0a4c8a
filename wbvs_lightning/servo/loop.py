"""The closed servo loop: look, estimate, move by IK (backing off where unreachable), repeat."""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from ..geometry import transform_interpolate, transform_interpolate_geodesic, transform_points
from ..masks import SUPPORT_TOLERANCE_M, MaskPredictor
from ..recipe import View
from ..sim.assets import ObjectAsset
from ..sim.kinematics import PandaKinematics, lowest_hand_height
from ..sim.robot import RobotSceneConfig
from .api import Servo, ServoConfig, ServoStep
from .controllers import Controller
from .episodes import Episode
from .metrics import add_metric, add_s_metric, pose_errors, strict_success
from .world import World


@dataclass(frozen=True)
class LoopConfig(ServoConfig):
    """The servo's settings (``api.ServoConfig``: gains, bounds, when it ends, returns and
    holds) and how the arm makes its moves. An episode ends after at most ``max_steps`` steps.
    An unreachable move is retried at each fraction of ``backoff`` (along the screw motion,
    then the geodesic, from the current camera pose to the command); where none is, the arm
    moves to the reachable pose nearest the command if that closes at least ``min_progress``
    of the distance to it (``None``: the servo is asked for another move,
    ``Servo.unreachable``, and without one the episode ends ``ik_failed``). A pose that puts
    the wrist camera or a fingertip less than ``table_clearance_m`` above the table top
    (``sim.kinematics.lowest_hand_height``) is unreachable: the arm would hit the table, and a
    camera inside it sees nothing; where no fraction of a move clears it, the move raised
    straight up to it is tried (``reach``; ``None``: no such check). A move back
    (``return``) goes to the joints the last move started from. With ``reduced_looks``, a
    current image that only a learned coarse stage reads is taken at that stage's own
    resolution (``Servo.look_size``: its training renders' size) where that is below the
    camera's, as a camera's lower-resolution mode; the target image and every other current
    image have the camera's resolution."""

    max_steps: int = 30
    backoff: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    min_progress: float | None = 0.2
    table_clearance_m: float | None = 0.03
    reduced_looks: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1")
        if not self.backoff or any(not 0 < f <= 1 for f in self.backoff):
            raise ValueError(f"backoff={self.backoff} must be fractions in (0, 1]")
        if self.min_progress is not None and not 0 < self.min_progress <= 1:
            raise ValueError(f"min_progress={self.min_progress} must lie in (0, 1], or be None")
        if self.table_clearance_m is not None and self.table_clearance_m < 0:
            raise ValueError(
                f"table_clearance_m={self.table_clearance_m} must be >= 0 m, or None (no check)"
            )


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
    def of(
        cls,
        source: str,
        segmenter: str | None,
        support_tolerance_m: float | None = SUPPORT_TOLERANCE_M,
    ) -> "PredictedMasks | None":
        """The masks of ``source`` (one of ``MASK_SOURCES``; ``simulator``: ``None``), off the
        support surface within ``support_tolerance_m`` (``MaskPredictor``)."""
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
        predictor = MaskPredictor.load(segmenter, support_tolerance_m)
        return cls(predictor, keep_target=source == "predicted-current")

    @property
    def source(self) -> str:
        return "predicted-current" if self.keep_target else "predicted"


@dataclass
class EpisodeResult:
    episode_id: int
    object_id: str
    controller: str
    status: str  # converged | uncertain | max_steps | ik_failed | lost_object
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
    end_ncc: float = math.nan  # an end after a small final move: its image check's NCC
    end_turn_deg: float = math.nan  # and the learned stage's estimate of the turn left there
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
    clearance_m: float | None = None,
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
    the command (the fraction returned is the share closed). With ``clearance_m``, no pose
    reached puts the hand lower than that above the table top (``lowest_hand_height``); where
    none of the command's fractions clears it, the command raised straight up to it is tried
    the same way, and the fraction returned is then the share of the ``pose_distance`` to the
    command closed (below 1)."""
    desired = np.asarray(T_world_desired, dtype=np.float64)
    found = _reach(kinematics, T_world_cam, desired, q, backoff, min_progress, clearance_m)
    if found is not None or clearance_m is None:
        return found
    raised = raised_to_clearance(desired, clearance_m)
    if raised is desired:
        return None
    found = _reach(kinematics, T_world_cam, raised, q, backoff, min_progress, clearance_m)
    if found is None:
        return None
    solution, _ = found
    closed = share_closed(T_world_cam, kinematics.camera_pose(solution), desired)
    return solution, min(max(closed, 0.0), 1 - 1e-6)


def share_closed(
    T_world_cam: np.ndarray, T_world_reached: np.ndarray, T_world_desired: np.ndarray
) -> float:
    """The share of the ``pose_distance`` from ``T_world_cam`` to ``T_world_desired`` that
    ``T_world_reached`` closes (below 0 where it went away)."""
    remaining = pose_distance(T_world_reached, T_world_desired)
    return 1 - remaining / max(pose_distance(T_world_cam, T_world_desired), 1e-12)


def raised_to_clearance(T_world_cam: np.ndarray, clearance_m: float) -> np.ndarray:
    """``T_world_cam`` ``(4, 4)`` itself where its hand clears the table top by ``clearance_m``
    (``lowest_hand_height``), else a copy moved straight up until it does."""
    below = clearance_m - float(lowest_hand_height(T_world_cam))
    if below <= 0:
        return T_world_cam
    raised = T_world_cam.copy()
    raised[2, 3] += below
    return raised


def _reach(
    kinematics: PandaKinematics,
    T_world_cam: np.ndarray,
    T_world_desired: np.ndarray,
    q: np.ndarray,
    backoff: tuple[float, ...],
    min_progress: float | None,
    clearance_m: float | None,
) -> tuple[np.ndarray, float] | None:
    """``reach`` to a command that clears the table (where ``clearance_m`` is given), each
    pose tried along the way checked too."""
    start = torch.from_numpy(np.asarray(T_world_cam, dtype=np.float64))
    goal = torch.from_numpy(T_world_desired)
    paths = (transform_interpolate, transform_interpolate_geodesic)  # the same at fraction 1

    def pose_at(fraction: float, path) -> np.ndarray:
        if fraction == 1:
            return goal.numpy()
        return path(start, goal, torch.tensor(fraction, dtype=torch.float64)).numpy()

    def clear(poses: np.ndarray) -> np.ndarray:
        if clearance_m is None:
            return np.ones(poses.shape[:-2], dtype=bool)
        return lowest_hand_height(poses) >= clearance_m - 1e-9

    largest = max(backoff)
    full = pose_at(largest, paths[0])
    if clear(full):
        solution, reached = kinematics.solve_camera_local(full, q)
        if reached:
            return solution, largest
    candidates = [
        (fraction, path)
        for fraction in sorted(backoff, reverse=True)
        for path in paths
        if fraction < 1 or path is paths[0]
    ]
    poses = np.stack([pose_at(fraction, path) for fraction, path in candidates])
    cleared = clear(poses)
    if not cleared.any():
        return _nearest(kinematics, T_world_cam, T_world_desired, q, min_progress, clear)
    fractions = [fraction for (fraction, _), kept in zip(candidates, cleared, strict=True) if kept]
    poses = poses[cleared]
    solutions, reached = kinematics.solve_camera_restarting(poses, q)
    if not reached.any():
        retries = ESCALATED_RETRIES * kinematics.retries
        solutions, reached = kinematics.solve_camera_restarting(poses[:1], q, retries)
    if reached.any():
        index = int(np.argmax(reached))  # the largest fraction reached
        return solutions[index], fractions[index]
    return _nearest(kinematics, T_world_cam, T_world_desired, q, min_progress, clear)


def _nearest(
    kinematics: PandaKinematics,
    T_world_cam: np.ndarray,
    T_world_desired: np.ndarray,
    q: np.ndarray,
    min_progress: float | None,
    clear: Callable[[np.ndarray], np.ndarray],
) -> tuple[np.ndarray, float] | None:
    """``reach``'s last resort: the pose nearest the command that local IK reaches from ``q``
    (and that is ``clear``), and the share of the distance it closes, if at least
    ``min_progress``."""
    if min_progress is None:
        return None
    nearest, _ = kinematics.solve_camera_local(np.asarray(T_world_desired, np.float64), q)
    reached_pose = kinematics.camera_pose(nearest)
    if not clear(reached_pose):
        return None
    progress = share_closed(T_world_cam, reached_pose, T_world_desired)
    return (nearest, progress) if progress >= min_progress else None


@dataclass
class StepTimes:
    """Seconds spent, summed over an episode's steps, in each part of the loop."""

    render: float = 0.0  # the renders after each move
    estimate: float = 0.0  # the controller's calls
    coarse: float = 0.0  # the part of ``estimate`` on coarse steps
    ik: float = 0.0  # the IK solves (back-offs included)
    segment: float = 0.0  # the current images' segmentation


def believed_intrinsics(episode: Episode, config: RobotSceneConfig) -> np.ndarray:
    """The ``(3, 3)`` camera matrix a controller is given for ``episode``: the camera's ``K``,
    or the episode's intrinsics error applied to it."""
    K = config.K.double().numpy()
    intrinsics = episode.perturbation.intrinsics if episode.perturbation else None
    return K if intrinsics is None else intrinsics.apply(K, config.image_size)


class EpisodeRun:
    """One episode's state, from its start joints: the arm, IK and the images around a
    ``api.Servo``, the object a user drives their own arm with. Each ``step`` reads in order:
    the servo decides on the current look, the arm moves (or holds, or returns), the loop looks
    again and records the step. Its images come from ``world`` (``world.World``: SAPIEN's
    ``PandaScene``, or any other renderer or camera), where the episode's perturbation is
    staged (current image ``k`` rendered as step ``k``); its intrinsics error is given to the
    servo, which otherwise gets the camera's ``K``. With ``masks``, the servo finds the masks
    with the segmenter instead of taking the simulator's."""

    def __init__(
        self,
        episode: Episode,
        asset: ObjectAsset,
        world: World,
        kinematics: PandaKinematics,
        controller: Controller,
        config: LoopConfig = DEFAULT_LOOP,
        masks: PredictedMasks | None = None,
    ) -> None:
        self.episode, self.asset, self.world, self.kinematics = episode, asset, world, kinematics
        self.config, self.masks = config, masks
        self.servo = Servo(controller, None if masks is None else masks.predictor, config)
        world.stage(episode.perturbation)
        believed = believed_intrinsics(episode, world.config)
        self.times = StepTimes()
        target = world.render(np.asarray(episode.q_target))
        keep_mask = masks is None or masks.keep_target
        self.servo.set_target(
            target.rgb,
            target.depth,
            believed,
            target.mask if keep_mask else None,
            episode.object_id,
            target.T_world_cam,
        )
        self.target = self.servo.target
        self.q = np.asarray(episode.q_start, dtype=np.float64)
        self.current = world.render(self.q, 0, self._look_size())
        self.T_world_object = np.asarray(world.T_world_object, np.float32)
        self.points = transform_points(
            torch.from_numpy(self.T_world_object), torch.from_numpy(asset.points)
        )
        self.goal = torch.from_numpy(self.target.T_world_cam)[None]
        self.views, self.step_adds = [self.target, self.current], [self._add(self.current)]
        self.stages, self.backoffs, self.held = "", 0, 0
        self.moved_from: np.ndarray | None = None  # the joints the last move started from
        self.full_move = True  # whether the arm made the whole of the last move
        self.end_check = math.nan, math.nan  # ServoStep.agreement, .learned_turn_deg at the end

    def _look_size(self) -> int | None:
        return self.servo.look_size if self.config.reduced_looks else None

    def _add(self, view: View) -> float:
        return float(
            add_metric(torch.from_numpy(view.T_world_cam)[None], self.goal, self.points)[0]
        )

    def step(self) -> str | None:
        """One step; the episode's final status if it ends here, else ``None``."""
        view = self.current
        answer = self.servo.step(
            view.rgb,
            view.depth,
            mask=None if self.masks is not None else view.mask,
            full_move=self.full_move,
            T_world_cam=view.T_world_cam,
        )
        self.times.segment += answer.segment_ms / 1000
        self.times.estimate += answer.estimate_ms / 1000
        self.current = self.views[-1] = self.servo.current  # with the mask the servo acted on
        if answer.status in ("converged", "uncertain"):
            self.end_check = answer.agreement, answer.learned_turn_deg
            return answer.status
        if answer.status == "coarse":
            self.times.coarse += answer.estimate_ms / 1000
        if answer.status == "lost":
            return "lost_object"
        if answer.status == "hold":
            self.held += 1
            self.moved_from = None
            self._look("H")
            return None
        self.held = 0
        if answer.status == "return":
            self.q, self.moved_from, self.full_move = self.moved_from, None, True
            self._look("R")
            return None
        return self._move(answer)

    def _move(self, answer: ServoStep) -> str | None:
        """Reach for the servo's move (another of the servo's if it is unreachable) and look."""
        reached = self._solve(answer)
        if reached is None:
            fallback = self.servo.unreachable()
            self.times.estimate += fallback.estimate_ms / 1000
            if fallback.status != "unreachable":
                answer, reached = fallback, self._solve(fallback)
        if reached is None:
            self.stages += _stage_letter(answer.status)
            return "ik_failed"
        self.moved_from = self.q
        self.q, fraction = reached
        self.backoffs += fraction < 1
        self.full_move = fraction == 1
        self._look(_stage_letter(answer.status))
        return None

    def _solve(self, answer: ServoStep) -> tuple[np.ndarray, float] | None:
        started = time.perf_counter()
        T_world_cam = np.asarray(self.current.T_world_cam, np.float64)
        found = reach(
            self.kinematics,
            T_world_cam,
            T_world_cam @ answer.T_cur_next,
            self.q,
            self.config.backoff,
            self.config.min_progress,
            self.config.table_clearance_m,
        )
        self.times.ik += time.perf_counter() - started
        return found

    def _look(self, letter: str) -> None:
        """Record the step as ``letter`` and take the next current image at ``q``."""
        self.stages += letter
        started = time.perf_counter()
        view = self.world.render(self.q, len(self.views) - 1, self._look_size())
        self.times.render += time.perf_counter() - started
        self.views.append(view)
        self.step_adds.append(self._add(view))
        self.current = view

    def result(self, status: str) -> EpisodeResult:
        """The episode as it ended with ``status``."""
        final = torch.from_numpy(self.current.T_world_cam)[None]
        rotation, translation = pose_errors(final, self.goal)
        start = torch.from_numpy(self.views[1].T_world_cam)[None]
        T_world_object = self.T_world_object
        centre = T_world_object[:3, :3] @ self.asset.center + T_world_object[:3, 3]
        return EpisodeResult(
            episode_id=self.episode.id,
            object_id=self.episode.object_id,
            controller=self.servo.name,
            status=status,
            steps=len(self.stages),
            add=self.step_adds[-1],
            add_s=float(add_s_metric(final, self.goal, self.points)[0]),
            rotation_error_deg=math.degrees(float(rotation[0])),
            translation_error_m=float(translation[0]),
            baseline_deg=self.episode.baseline_deg,
            perturbations=self.episode.kinds,
            start_add=self.step_adds[0],
            start_translation_m=float(pose_errors(start, self.goal)[1][0]),
            target_distance_m=float(np.linalg.norm(self.target.T_world_cam[:3, 3] - centre)),
            stages=self.stages,
            backoffs=int(self.backoffs),
            render_ms=1000 * self.times.render,
            estimate_ms=1000 * self.times.estimate,
            coarse_estimate_ms=1000 * self.times.coarse,
            ik_ms=1000 * self.times.ik,
            segment_ms=1000 * self.times.segment,
            end_ncc=self.end_check[0],
            end_turn_deg=self.end_check[1],
            views=self.views,
            step_adds=self.step_adds,
        )


def _stage_letter(status: str) -> str:
    return "F" if status == "fine" else "C"


def run_episode(
    episode: Episode,
    asset: ObjectAsset,
    world: World,
    kinematics: PandaKinematics,
    controller: Controller,
    config: LoopConfig = DEFAULT_LOOP,
    masks: PredictedMasks | None = None,
) -> EpisodeResult:
    """Run one episode (``EpisodeRun``); it stops on a small final move, a lost object, an
    unreachable move (even backed off) or after ``config.max_steps`` steps."""
    run = EpisodeRun(episode, asset, world, kinematics, controller, config, masks)
    for _ in range(config.max_steps):
        if status := run.step():
            return run.result(status)
    if (
        run.servo.settling
        and run.full_move
        and (status := run.step()) in ("converged", "uncertain")
    ):
        return run.result(status)  # the last step's small final move, judged on its image
    return run.result("lost_object" if run.held else "max_steps")

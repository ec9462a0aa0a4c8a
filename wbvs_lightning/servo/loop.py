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
from ..sim.kinematics import PandaKinematics
from .controllers import Command, Controller
from .episodes import Episode
from .metrics import add_metric, add_s_metric, appearance_agreement, pose_errors, strict_success
from .world import World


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
    every other current image have the camera's resolution. An episode the controller ends
    is ``converged`` only where the object's whole appearance in the last image agrees with
    the target image's (``metrics.appearance_agreement`` at least ``agree_ncc``), else
    ``uncertain``: a fine stage's matches can agree on the wrong side of a symmetric-looking
    object (0 turns the check off)."""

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
    agree_ncc: float = 0.75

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
        if not 0 <= self.agree_ncc < 1:
            raise ValueError(f"agree_ncc={self.agree_ncc} must lie in [0, 1) (0: no check)")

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


@dataclass
class StepTimes:
    """Seconds spent, summed over an episode's steps, in each part of the loop."""

    render: float = 0.0  # the renders after each move
    estimate: float = 0.0  # the controller's calls
    coarse: float = 0.0  # the part of ``estimate`` on coarse steps
    ik: float = 0.0  # the IK solves (back-offs included)
    segment: float = 0.0  # the current images' segmentation


class EpisodeRun:
    """One episode's state, from its start joints. Each ``step`` reads in order: the controller
    decides on the current look, the arm moves (or holds, or returns), the loop looks again and
    records the step. Its images come from ``world`` (``world.World``: SAPIEN's ``PandaScene``,
    or any other renderer or camera), where the episode's perturbation is staged (current
    image ``k`` rendered as step ``k``); its intrinsics error is given to the controller, which
    otherwise gets the camera's ``K``. With ``masks``, the controller sees the segmenter's
    masks instead of the simulator's."""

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
        self.controller, self.config, self.masks = controller, config, masks
        world.stage(episode.perturbation)
        K = world.config.K.double().numpy()
        intrinsics = episode.perturbation.intrinsics if episode.perturbation else None
        controller.set_intrinsics(
            K if intrinsics is None else intrinsics.apply(K, world.config.image_size)
        )
        self.times = StepTimes()
        controller.reset()
        self.target = self._segmented(world.render(np.asarray(episode.q_target)), target=True)
        self.q = np.asarray(episode.q_start, dtype=np.float64)
        self.current = self._segmented(world.render(self.q, 0, self._look_size()))
        self.T_world_object = np.asarray(world.T_world_object, np.float32)
        self.points = transform_points(
            torch.from_numpy(self.T_world_object), torch.from_numpy(asset.points)
        )
        self.goal = torch.from_numpy(self.target.T_world_cam)[None]
        self.views, self.step_adds = [self.target, self.current], [self._add(self.current)]
        self.stages, self.backoffs, self.held = "", 0, 0
        self.moved_from: np.ndarray | None = None  # the joints the last move started from
        self.returned = 0  # returns in a row
        self._last_estimate = 0.0  # seconds of the last decision

    def _segmented(self, view: View, target: bool = False) -> View:
        if self.masks is None or (target and self.masks.keep_target):
            return view
        return self.masks.apply(view, self.episode.object_id)

    def _look_size(self) -> int | None:
        size = self.controller.look_size() if self.config.reduced_looks else None
        return size if size is not None and size < self.world.config.image_size else None

    def _add(self, view: View) -> float:
        return float(
            add_metric(torch.from_numpy(view.T_world_cam)[None], self.goal, self.points)[0]
        )

    def step(self) -> str | None:
        """One step; the episode's final status if it ends here, else ``None``."""
        command = self._decide()
        if command is None:
            return self._stand()
        return self._move(command)

    def _decide(self) -> Command | None:
        started = time.perf_counter()
        command = self.controller.command(self.current, self.target)
        self._last_estimate = time.perf_counter() - started
        self.times.estimate += self._last_estimate
        return command

    def _stand(self) -> str | None:
        """No command: undo a move that lost the object, else hold still and look again."""
        if self.moved_from is not None and self.returned < self.config.returns:
            self.q, self.moved_from, self.returned = self.moved_from, None, self.returned + 1
            self.controller.returned()
            self._look("R")
            return None
        self.moved_from = None
        self.held += 1
        if self.held > self.config.hold_steps:
            return "lost_object"
        self._look("H")
        return None

    def _move(self, command: Command) -> str | None:
        """Reach for the command (the controller's fallback if it is unreachable), look, and
        whether the move ends the episode."""
        self.held = 0
        if not self.stages.endswith("R"):
            self.returned = 0  # the last move kept the object in view: a full move again
        if command.stage == "coarse":
            self.times.coarse += self._last_estimate
        reached = self._solve(command)
        if reached is None:
            started = time.perf_counter()
            fallback = self.controller.unreachable(self.current, self.target)
            self.times.estimate += time.perf_counter() - started
            if fallback is not None:
                command, reached = fallback, self._solve(fallback)
        if reached is None:
            self.stages += _stage_letter(command)
            return "ik_failed"
        rotation, translation = pose_errors(
            torch.from_numpy(np.asarray(command.T_world_cam, np.float64))[None],
            torch.from_numpy(np.asarray(self.current.T_world_cam, np.float64))[None],
        )
        self.moved_from = self.q
        self.q, fraction = reached
        self.backoffs += fraction < 1
        self._look(_stage_letter(command))
        small = (
            float(translation[0]) < self.config.stop_translation_m
            and math.degrees(float(rotation[0])) < self.config.stop_rotation_deg
        )
        if not (command.final and small and fraction == 1):
            return None
        return "converged" if self._agrees() else "uncertain"

    def _agrees(self) -> bool:
        """Whether the last image shows the object as the target image does, as a whole."""
        if self.config.agree_ncc == 0:
            return True
        current, target = self.current, self.target
        agreement = appearance_agreement(current.rgb, current.mask, target.rgb, target.mask)
        return agreement >= self.config.agree_ncc

    def _solve(self, command: Command) -> tuple[np.ndarray, float] | None:
        started = time.perf_counter()
        desired = self.config.scaled(self.current, command)
        if self.returned:  # each return halves the move
            desired = transform_interpolate(
                torch.from_numpy(np.asarray(self.current.T_world_cam, np.float64)),
                torch.from_numpy(desired),
                torch.tensor(0.5**self.returned, dtype=torch.float64),
            ).numpy()
        found = reach(
            self.kinematics,
            self.current.T_world_cam,
            desired,
            self.q,
            self.config.backoff,
            self.config.min_progress,
        )
        self.times.ik += time.perf_counter() - started
        return found

    def _look(self, letter: str) -> None:
        """Record the step as ``letter`` and take the next current image at ``q``."""
        self.stages += letter
        started = time.perf_counter()
        view = self.world.render(self.q, len(self.views) - 1, self._look_size())
        self.times.render += time.perf_counter() - started
        started = time.perf_counter()
        view = self._segmented(view)
        self.times.segment += time.perf_counter() - started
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
            controller=self.controller.name,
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
            views=self.views,
            step_adds=self.step_adds,
        )


def _stage_letter(command: Command) -> str:
    return "F" if command.stage == "fine" else "C"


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
    return run.result("lost_object" if run.held else "max_steps")

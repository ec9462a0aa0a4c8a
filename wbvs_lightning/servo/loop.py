"""The closed servo loop: look, estimate, move by IK (backing off where unreachable), repeat."""

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..geometry import transform_interpolate, transform_points
from ..sim.assets import ObjectAsset
from ..sim.robot import PandaKinematics, PandaScene
from ..sim.scene import View
from .controllers import Command, Controller
from .episodes import Episode
from .metrics import add_metric, add_s_metric, pose_errors, strict_success


@dataclass(frozen=True)
class LoopConfig:
    """Loop settings. ``coarse_gain`` / ``fine_gain``: the fraction of each stage's estimated
    move taken per step. An unreachable step is retried at each fraction of ``backoff`` (along
    the screw motion from the current camera pose to the command). A stage whose command is
    ``final`` ends the episode once its estimated move is below ``stop_translation_m`` and
    ``stop_rotation_deg``."""

    max_steps: int = 30
    coarse_gain: float = 1.0
    fine_gain: float = 1.0
    backoff: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    stop_translation_m: float = 0.002
    stop_rotation_deg: float = 0.3

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1")
        for key in ("coarse_gain", "fine_gain"):
            if not 0 < getattr(self, key) <= 1:
                raise ValueError(f"{key}={getattr(self, key)} must lie in (0, 1]")
        if not self.backoff or any(not 0 < f <= 1 for f in self.backoff):
            raise ValueError(f"backoff={self.backoff} must be fractions in (0, 1]")
        if self.stop_translation_m <= 0 or self.stop_rotation_deg <= 0:
            raise ValueError("stop_translation_m and stop_rotation_deg must be positive")

    def gain(self, stage: str) -> float:
        return self.fine_gain if stage == "fine" else self.coarse_gain

    def scaled(self, current: View, command: Command) -> np.ndarray:
        """The pose ``gain`` of the way from the current camera to the command."""
        return transform_interpolate(
            torch.from_numpy(np.asarray(current.T_world_cam, np.float64)),
            torch.from_numpy(np.asarray(command.T_world_cam, np.float64)),
            torch.tensor(self.gain(command.stage), dtype=torch.float64),
        ).numpy()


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
    start_add: float  # metres, ADD of the start pose
    stages: str  # one letter per step: C coarse, F fine
    backoffs: int  # steps taken at less than the full commanded move
    render_ms: float  # summed over the steps' renders (after each move)
    estimate_ms: float  # summed over the steps' controller calls
    coarse_estimate_ms: float  # the part of estimate_ms on coarse steps
    ik_ms: float  # summed over the steps' IK solves (back-offs included)
    views: list[View] = field(default_factory=list, repr=False)
    step_adds: list[float] = field(default_factory=list, repr=False)  # per view after target

    @property
    def strict_success(self) -> bool:
        return strict_success(self.translation_error_m, self.rotation_error_deg)


def reach(
    kinematics: PandaKinematics,
    T_world_cam: np.ndarray,
    T_world_desired: np.ndarray,
    q: np.ndarray,
    backoff: tuple[float, ...],
) -> tuple[np.ndarray, float] | None:
    """Joint angles for the largest reachable fraction of ``backoff`` of the move from
    ``T_world_cam`` to ``T_world_desired`` (along the screw motion), and that fraction; ``None``
    if none is reachable. The full move is tried by local IK from ``q``; failing that, every
    fraction at once by the restarting solver; failing that, the smaller fractions by local
    IK."""
    fractions = torch.tensor(sorted(backoff, reverse=True), dtype=torch.float64)
    start = torch.from_numpy(np.asarray(T_world_cam, dtype=np.float64))
    goal = torch.from_numpy(np.asarray(T_world_desired, dtype=np.float64))
    poses = transform_interpolate(start.expand(len(fractions), 4, 4), goal, fractions)
    solution, reached = kinematics.solve_camera_local(poses[0].numpy(), q)
    if reached:
        return solution, float(fractions[0])
    solved = kinematics.solve_camera(poses.float(), torch.from_numpy(q).float())
    reachable = torch.nonzero(solved.success).flatten()
    if len(reachable):
        index = int(reachable[0])  # the largest fraction the restarting solver reaches
        return solved.q[index].double().numpy(), float(fractions[index])
    for pose, fraction in zip(poses[1:].numpy(), fractions[1:].tolist(), strict=True):
        solution, reached = kinematics.solve_camera_local(pose, q)
        if reached:
            return solution, fraction
    return None


def run_episode(
    episode: Episode,
    asset: ObjectAsset,
    scene: PandaScene,
    kinematics: PandaKinematics,
    controller: Controller,
    config: LoopConfig = LoopConfig(),
) -> EpisodeResult:
    """Run one episode from its start joints; stops on a small final move, a lost object, an
    unreachable move (even backed off) or after ``config.max_steps`` steps."""
    target = scene.render(np.asarray(episode.q_target))
    q = np.asarray(episode.q_start, dtype=np.float64)
    current = scene.render(q)
    points = transform_points(
        torch.from_numpy(scene.T_world_object), torch.from_numpy(asset.points)
    )
    goal = torch.from_numpy(target.T_world_cam)[None]

    def add_of(view: View) -> float:
        return float(add_metric(torch.from_numpy(view.T_world_cam)[None], goal, points)[0])

    def solve(command: Command) -> tuple[np.ndarray, float] | None:
        started = time.perf_counter()
        found = reach(
            kinematics, current.T_world_cam, config.scaled(current, command), q, config.backoff
        )
        timing["ik"] += time.perf_counter() - started
        return found

    controller.reset()
    views, step_adds = [target, current], [add_of(current)]
    status, stages, backoffs = "max_steps", "", 0
    timing = {"render": 0.0, "estimate": 0.0, "coarse": 0.0, "ik": 0.0}
    for _ in range(config.max_steps):
        started = time.perf_counter()
        command = controller.command(current, target)
        elapsed = time.perf_counter() - started
        timing["estimate"] += elapsed
        if command is None:
            status = "lost_object"
            break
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
        q, fraction = reached
        backoffs += fraction < 1
        started = time.perf_counter()
        current = scene.render(q)
        timing["render"] += time.perf_counter() - started
        views.append(current)
        step_adds.append(add_of(current))
        small = (
            float(translation[0]) < config.stop_translation_m
            and math.degrees(float(rotation[0])) < config.stop_rotation_deg
        )
        if command.final and small and fraction == 1:
            status = "converged"
            break
    final = torch.from_numpy(current.T_world_cam)[None]
    rotation, translation = pose_errors(final, goal)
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
        start_add=step_adds[0],
        stages=stages,
        backoffs=int(backoffs),
        render_ms=1000 * timing["render"],
        estimate_ms=1000 * timing["estimate"],
        coarse_estimate_ms=1000 * timing["coarse"],
        ik_ms=1000 * timing["ik"],
        views=views,
        step_adds=step_adds,
    )

"""The closed servo loop: look, estimate, move by IK, repeat."""

from dataclasses import dataclass, field

import numpy as np
import torch

from ..geometry import transform_points
from ..sim.assets import ObjectAsset
from ..sim.robot import PandaKinematics, PandaScene
from ..sim.scene import View
from .controllers import Controller
from .episodes import Episode
from .metrics import add_metric, pose_errors


@dataclass
class EpisodeResult:
    episode_id: int
    object_id: str
    controller: str
    status: str  # converged | max_steps | ik_failed | lost_object
    steps: int
    add: float  # metres, at the pose where the episode ended (failures included)
    rotation_error_deg: float
    translation_error_m: float
    baseline_deg: float
    views: list[View] = field(default_factory=list, repr=False)


def run_episode(
    episode: Episode,
    asset: ObjectAsset,
    scene: PandaScene,
    kinematics: PandaKinematics,
    controller: Controller,
    max_steps: int = 8,
    stop_translation: float = 0.005,
    stop_rotation_deg: float = 1.0,
) -> EpisodeResult:
    """Run one episode; stops when the commanded move is below the thresholds."""
    target = scene.render(np.asarray(episode.q_target))
    q = torch.tensor(episode.q_start, dtype=torch.float32)
    current = scene.render(q.numpy())
    views, status, steps = [target, current], "max_steps", 0
    for _ in range(max_steps):
        steps += 1
        desired = controller.next_camera_pose(current, target)
        if desired is None:
            status = "lost_object"
            break
        solution = kinematics.solve_camera(torch.from_numpy(desired)[None].float(), q[None])
        if not bool(solution.success[0]):
            status = "ik_failed"
            break
        rotation, translation = pose_errors(
            torch.from_numpy(desired)[None], torch.from_numpy(current.T_world_cam)[None]
        )
        q = solution.q[0]
        current = scene.render(q.numpy())
        views.append(current)
        if controller.single_step or (
            float(translation) < stop_translation
            and np.degrees(float(rotation)) < stop_rotation_deg
        ):
            status = "converged"
            break
    final = torch.from_numpy(current.T_world_cam)[None]
    goal = torch.from_numpy(target.T_world_cam)[None]
    points = transform_points(
        torch.from_numpy(scene.T_world_object), torch.from_numpy(asset.points)
    )
    rotation, translation = pose_errors(final, goal)
    return EpisodeResult(
        episode_id=episode.id,
        object_id=episode.object_id,
        controller=controller.name,
        status=status,
        steps=steps,
        add=float(add_metric(final, goal, points)[0]),
        rotation_error_deg=float(np.degrees(float(rotation[0]))),
        translation_error_m=float(translation[0]),
        baseline_deg=episode.baseline_deg,
        views=views,
    )

"""The servo API with a free-flying camera (a benchmark, not a test): ``load_servo``'s controller
drives Mitsuba's camera from an episode's start pose to its target image, every move made
exactly as answered, with no arm, IK or SAPIEN in the loop: the controller alone, in the
renderer no part of it was fitted to, as on a user's own camera."""

import math
import time

import numpy as np
import pandas as pd
import torch

from ..servo.api import Servo, ServoConfig, load_servo
from ..servo.episodes import Episode, first_per_object, load_episodes, resolve_episodes_path
from ..servo.loop import believed_intrinsics
from ..servo.metrics import pose_errors, strict_success
from ..sim.kinematics import PandaKinematics
from ..sim.mitsuba_scene import MitsubaScene, PathTracing
from ..sim.worlds import world_per_object

CLOSE_DEG, CLOSE_M = 5.0, 0.02  # a `converged` end farther than this from the target is false


def free_episode(
    servo: Servo,
    world: MitsubaScene,
    episode: Episode,
    kinematics: PandaKinematics,
    max_steps: int,
    masks: str,
) -> dict:
    """One episode: the target image at the target joints' camera, then the camera from the
    start joints' pose moved by each answer; ``masks``: ``simulator`` (Mitsuba's) or
    ``predicted`` (the servo's segmenter, target included)."""
    world.stage(episode.perturbation)
    believed = believed_intrinsics(episode, world.config)
    simulator = masks == "simulator"
    T_world_target = kinematics.camera_pose(np.asarray(episode.q_target, np.float64))
    target = world.render_at(T_world_target)
    servo.set_target(
        target.rgb, target.depth, believed, target.mask if simulator else None, episode.object_id
    )
    T_world_cam = kinematics.camera_pose(np.asarray(episode.q_start, np.float64))
    times = {"render_s": 0.0, "segment_ms": 0.0, "estimate_ms": 0.0}
    status, steps = "max_steps", 0
    for look in range(max_steps + 1):
        started = time.perf_counter()
        view = world.render_at(T_world_cam, look, servo.look_size)
        times["render_s"] += time.perf_counter() - started
        answer = servo.step(view.rgb, view.depth, mask=view.mask if simulator else None)
        times["segment_ms"] += answer.segment_ms
        times["estimate_ms"] += answer.estimate_ms
        if answer.done:
            status = answer.status
            break
        if look == max_steps:
            break
        T_world_cam = T_world_cam @ answer.T_cur_next
        steps += 1
    rotation, translation = pose_errors(
        torch.from_numpy(T_world_cam)[None], torch.from_numpy(T_world_target)[None]
    )
    rotation_deg, translation_m = math.degrees(float(rotation[0])), float(translation[0])
    return {
        "episode": episode.id,
        "object": episode.object_id,
        "status": status,
        "steps": steps,
        "rotation_deg": rotation_deg,
        "translation_m": translation_m,
        "strict": strict_success(translation_m, rotation_deg),
        "false_converged": status == "converged"
        and (rotation_deg > CLOSE_DEG or translation_m > CLOSE_M),
        "render_ms": 1000 * times["render_s"] / max(steps + 1, 1),
        "segment_ms": times["segment_ms"] / max(steps + 1, 1),
        "estimate_ms": times["estimate_ms"] / max(steps + 1, 1),
    }


def free_camera_results(
    checkpoint: str,
    segmenter: str | None,
    episodes_file: str,
    per_object: int | None,
    max_steps: int,
    config: ServoConfig,
    tracing: PathTracing,
    asset_root: str | None = None,
) -> pd.DataFrame:
    """One row per episode (``free_episode``) of the file, or of its first ``per_object``
    episodes of each object; the segmenter's masks where ``segmenter`` is given."""
    if max_steps < 1:
        raise ValueError(f"--max_steps={max_steps} must be >= 1")
    if per_object is not None and per_object < 1:
        raise ValueError(f"--per_object={per_object} must be >= 1 (or left out: every episode)")
    servo = load_servo(checkpoint, segmenter, config)
    episodes, scene_config = load_episodes(resolve_episodes_path(episodes_file), None)
    if per_object is not None:
        episodes = first_per_object(episodes, per_object)
    world_of = world_per_object("mitsuba", scene_config, asset_root, tracing)
    kinematics = PandaKinematics()
    masks = "simulator" if segmenter is None else "predicted"
    rows = [
        free_episode(servo, world_of(e.object_id), e, kinematics, max_steps, masks)
        for e in episodes
    ]
    return pd.DataFrame(rows)


def summary(results: pd.DataFrame) -> pd.DataFrame:
    """Per object and overall: episodes, strict success, the share ending ``converged``, the
    false ``converged`` ends, the median rotation error, steps, and ms a step."""
    every = results.assign(object="overall")
    grouped = pd.concat([results, every]).groupby("object", sort=False)
    return pd.DataFrame(
        {
            "episodes": grouped.size(),
            "strict": grouped["strict"].mean(),
            "converged": grouped["status"].apply(lambda s: float((s == "converged").mean())),
            "false converged": grouped["false_converged"].sum(),
            "median deg": grouped["rotation_deg"].median(),
            "steps": grouped["steps"].mean(),
            "render ms": grouped["render_ms"].mean(),
            "segment ms": grouped["segment_ms"].mean(),
            "estimate ms": grouped["estimate_ms"].mean(),
        }
    ).reset_index()

"""The learned stage's one-shot estimate (a benchmark, not a test): the first coarse step of
every episode of a servo file, as the loop takes it (the start image at the model's look size,
the target image at the camera's, the light matched), scored against the target camera."""

import math

import numpy as np
import pandas as pd
import torch

from ..servo.controllers import make_controller
from ..servo.episodes import load_episodes, resolve_episodes_path
from ..servo.metrics import pose_errors
from ..sim.mitsuba_scene import PathTracing
from ..sim.worlds import check_world, world_per_object


def first_step_errors(
    checkpoint: str,
    files: list[str],
    rolls: list[int],
    asset_root: str | None = None,
    world: str = "sapien",
    tracing: PathTracing = PathTracing(),
    reduced_looks: bool = True,
) -> pd.DataFrame:
    """One row per episode and ``rolls`` value: ``file``, ``episode``, ``object``, ``rolls``,
    ``rotation_deg`` and ``translation_m`` of the commanded camera from the target camera
    (``nan`` where the stage cannot act: no depth on the object), the images rendered in
    ``world`` (``sim.worlds``); the start image at the model's look size with
    ``reduced_looks`` (as the loop's ``--loop.reduced_looks``), else at the camera's."""
    check_world(world)
    rows = []
    controllers = {r: make_controller("ours", checkpoint, rolls=r) for r in rolls}
    look_size = next(iter(controllers.values())).look_size() if reduced_looks else None
    for name in files:
        episodes, scene_config = load_episodes(resolve_episodes_path(name), None)
        K = scene_config.K.numpy()
        for controller in controllers.values():
            controller.check_camera(scene_config.fov_deg)  # as the servo tool checks it
            controller.set_intrinsics(K)
        world_of = world_per_object(world, scene_config, asset_root, tracing)
        for episode in episodes:
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            target = scene.render(np.asarray(episode.q_target))
            current = scene.render(np.asarray(episode.q_start), 0, look_size)
            for r, controller in controllers.items():
                command = controller.command(current, target)
                rotation, translation = (math.nan, math.nan)
                if command is not None:
                    errors = pose_errors(
                        torch.from_numpy(command.T_world_cam.astype(np.float64))[None],
                        torch.from_numpy(target.T_world_cam.astype(np.float64))[None],
                    )
                    rotation, translation = math.degrees(float(errors[0][0])), float(errors[1][0])
                rows.append(
                    {
                        "file": name,
                        "episode": episode.id,
                        "object": episode.object_id,
                        "rolls": r,
                        "rotation_deg": rotation,
                        "translation_m": translation,
                    }
                )
    return pd.DataFrame(rows)


def summary(errors: pd.DataFrame) -> pd.DataFrame:
    """Per object (and ``all``) and ``rolls``: the median rotation error and the shares of
    episodes whose first step lands within 10 and 20 deg of the target camera."""
    every = errors.assign(object="all")
    grouped = pd.concat([errors, every]).groupby(["object", "rolls"])["rotation_deg"]
    return pd.DataFrame(
        {
            "median deg": grouped.median(),
            "< 10 deg": grouped.apply(lambda values: float((values < 10).mean())),
            "< 20 deg": grouped.apply(lambda values: float((values < 20).mean())),
            "episodes": grouped.size(),
        }
    ).reset_index()

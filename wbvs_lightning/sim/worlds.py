"""The worlds a servo run or a benchmark can render its episodes in, by name: SAPIEN's
rasteriser (``robot.PandaScene``, the renderer everything was trained on) or Mitsuba's path
tracer (``mitsuba_scene.MitsubaScene``, a test domain only)."""

import os
from collections.abc import Callable
from functools import cache

from .assets import ObjectAsset, load_objects
from .mitsuba_scene import MitsubaScene, PathTracing, import_mitsuba
from .robot import PandaScene, RobotSceneConfig

WORLDS = ("sapien", "mitsuba")


def check_world(kind: str) -> None:
    """A known world whose renderer is installed (before any long work)."""
    if kind not in WORLDS:
        raise ValueError(f"--world={kind!r} must be one of {', '.join(WORLDS)}")
    if kind == "mitsuba":
        import_mitsuba()


def make_world(
    kind: str,
    asset: ObjectAsset,
    config: RobotSceneConfig,
    asset_root: str | os.PathLike | None = None,
    tracing: PathTracing = PathTracing(),
) -> PandaScene | MitsubaScene:
    """The ``servo.world.World`` of ``kind`` showing ``asset`` (``asset_root``: where the
    distractors' meshes are; ``tracing``: how Mitsuba renders)."""
    check_world(kind)
    if kind == "sapien":
        return PandaScene(asset, config, asset_root=asset_root)
    return MitsubaScene(asset, config, tracing, asset_root=asset_root)


def world_per_object(
    kind: str,
    config: RobotSceneConfig,
    asset_root: str | os.PathLike | None = None,
    tracing: PathTracing = PathTracing(),
) -> Callable[[str], PandaScene | MitsubaScene]:
    """Object id -> the world of ``kind`` showing it, built on its first request (one world
    per object, as a scene is costly to build)."""
    check_world(kind)

    @cache
    def world(object_id: str) -> PandaScene | MitsubaScene:
        asset = load_objects([object_id], asset_root)[0]
        return make_world(kind, asset, config, asset_root, tracing)

    return world

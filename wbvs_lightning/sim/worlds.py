"""The worlds a servo run or a benchmark can render its episodes in, by name: SAPIEN's
rasteriser (``robot.PandaScene``, the renderer everything was trained on) or Mitsuba's path
tracer (``mitsuba_scene.MitsubaScene``, a test domain only)."""

import os

from .assets import ObjectAsset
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

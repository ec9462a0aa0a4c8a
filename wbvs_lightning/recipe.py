"""The ground floor: what a model's images are made of. ``RenderConfig`` (how views are
rendered), ``PairConfig`` (how two views become a pair), ``InputRecipe`` (the part of both that
must match between training, evaluation and a servo camera) and ``View`` (one render). Every
layer reads these; this module imports nothing of the package but ``geometry``."""

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from .geometry import intrinsics_from_fov

# (kind, size): box half extents, sphere radius, capsule (radius, half length), metres
OCCLUDER_SHAPES = [
    ("box", (0.015, 0.015, 0.015)),
    ("box", (0.03, 0.01, 0.02)),
    ("box", (0.04, 0.008, 0.008)),
    ("sphere", 0.02),
    ("sphere", 0.03),
    ("capsule", (0.01, 0.035)),
]


# the paper's objects that ship (six of its seven): what the models train on by default
DEFAULT_OBJECTS = [
    "002_master_chef_can",
    "003_cracker_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "009_gelatin_box",
    "035_power_drill",
]

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply", ".stl", ".off")


def is_mesh_path(object_id: str) -> bool:
    """Whether an entry of ``data.objects`` names a mesh file rather than a packaged id."""
    return Path(object_id).suffix.lower() in MESH_SUFFIXES


def object_id_of(entry: str) -> str:
    """The id of a ``data.objects`` entry: a mesh file's stem, a views folder's name, else the
    packaged id itself."""
    return Path(entry).stem if is_mesh_path(entry) else Path(entry).name


MAX_RENDER_SIZE = 2048  # px of a render's side (image_size * supersample), as the wrist camera


@dataclass(frozen=True)
class RenderConfig:
    """How views are rendered. Everything here changes the images, so it keys the view bank.

    ``lights`` (with ``randomize_lighting``): 0 lights every view by a fresh random light, so
    the two views of a pair are lit differently; ``N >= 1`` lights each object's bank views by
    ``N`` random lights (view ``i`` by light ``i mod N``) and draws a pair's two views under one
    of them, as a servo's current and target images share their scene's light (online: each
    pair's views share one fresh light). Shading then tells the camera's motion as well.

    ``elevation_sampling``: the cameras area-uniform on the hemisphere above
    ``min_elevation_deg`` (``area``), or uniform in elevation (``uniform``: 3.4 times as many
    views from above 70 deg: a quarter of them, against 7 % of the area, as a camera looking
    down on a table sees the objects).
    """

    image_size: int = 64
    supersample: int = 2
    fov_deg: float = 45.0
    radius_range: tuple[float, float] = (0.4, 0.6)
    lookat_jitter: float = 0.04
    min_elevation_deg: float = 10.0
    max_occluders: int = 2
    occluder_probability: float = 0.5
    randomize_lighting: bool = True
    lights: int = 0
    background: Literal["random", "black"] = "random"
    elevation_sampling: Literal["area", "uniform"] = "area"
    min_mask_fraction: float = 0.01
    allow_truncation: bool = False

    def __post_init__(self) -> None:
        low, high = self.radius_range
        checks = {
            "image_size": self.image_size >= 16 and self.render_size <= MAX_RENDER_SIZE,
            "supersample": 1 <= self.supersample <= 4,
            "fov_deg": 1.0 <= self.fov_deg <= 150.0,
            "radius_range": 0.05 <= low <= high <= 10.0,
            "lookat_jitter": self.lookat_jitter >= 0,
            "min_elevation_deg": 0.0 <= self.min_elevation_deg < 90.0,
            "max_occluders": 0 <= self.max_occluders <= len(OCCLUDER_SHAPES),
            "occluder_probability": 0.0 <= self.occluder_probability <= 1.0,
            "lights": self.lights >= 0,
            "background": self.background in ("random", "black"),
            "elevation_sampling": self.elevation_sampling in ("area", "uniform"),
            "min_mask_fraction": 0.0 < self.min_mask_fraction < 1.0,
        }
        hints = {
            "image_size": f"at least 16 px, and image_size * supersample at most {MAX_RENDER_SIZE}",
            "supersample": "an integer in 1..4",
            "fov_deg": "degrees in [1, 150]",
            "radius_range": "metres with 0.05 <= min <= max <= 10",
            "max_occluders": f"0..{len(OCCLUDER_SHAPES)}",
            "background": "'random' or 'black'",
            "elevation_sampling": "'area' or 'uniform'",
            "lights": "0 (a light per view) or the number of lights per object",
        }
        for key, ok in checks.items():
            if not ok:
                value = getattr(self, key)
                raise ValueError(
                    f"render.{key}={value!r} is invalid: {hints.get(key, 'see RenderConfig')}"
                )

    @property
    def shared_lights(self) -> int:
        """How many lights the pairs of an object's views are kept under (0: any two views)."""
        return self.lights if self.randomize_lighting else 0

    @property
    def render_size(self) -> int:
        """Side of the rendered image: ``image_size * supersample``; pairs are reduced to
        ``image_size`` after centering, which keeps zoomed-in centred views sharp."""
        return self.image_size * self.supersample

    @property
    def K(self) -> torch.Tensor:
        """``(3, 3)`` OpenCV intrinsics of the ``image_size`` images the model sees."""
        return intrinsics_from_fov(math.radians(self.fov_deg), self.image_size, self.image_size)

    @property
    def render_K(self) -> torch.Tensor:
        """``(3, 3)`` OpenCV intrinsics of the ``render_size`` renders."""
        return intrinsics_from_fov(math.radians(self.fov_deg), self.render_size, self.render_size)

    def to_dict(self) -> dict:
        """The fields, ``elevation_sampling`` only where it is not ``area`` (so the banks of
        configs from before it keep their keys)."""
        fields = asdict(self)
        if fields["elevation_sampling"] == "area":
            del fields["elevation_sampling"]
        return fields


@dataclass
class View:
    """One render at ``render_size``. ``rgb`` uint8 ``(H, W, 3)``; ``mask`` bool ``(H, W)``, the
    visible object pixels; ``depth`` float32 ``(H, W)``, metres along the optical axis (0 on the
    background); ``T_world_cam`` float32 ``(4, 4)`` OpenCV camera pose in the object's frame."""

    rgb: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    T_world_cam: np.ndarray


@dataclass(frozen=True)
class PairConfig:
    """How a pair is presented to the model.

    ``centering`` warps both views so the object is centred at ``object_size`` (sqrt of the mask
    area as a fraction of the image side) and reduces ``p`` to the rotation between the two
    virtual cameras; without it ``p`` is the full relative pose of the real cameras.
    ``mask_background`` blacks out everything but the object (the paper feeds segmented images).
    Pairs are drawn with a relative camera rotation in ``[min_angle_deg, max_angle_deg]``.
    """

    centering: bool = True
    object_size: float = 0.5
    mask_background: bool = False
    min_angle_deg: float = 0.0
    max_angle_deg: float = 180.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.object_size <= 1.0:
            raise ValueError(f"object_size={self.object_size!r} must be a fraction in [0.05, 1]")
        if not 0.0 <= self.min_angle_deg < self.max_angle_deg <= 180.0:
            raise ValueError(
                f"min_angle_deg={self.min_angle_deg!r}, max_angle_deg={self.max_angle_deg!r}: "
                "need 0 <= min < max <= 180"
            )

    def accepts_angle(self, angle_rad: np.ndarray | float) -> np.ndarray | bool:
        degrees = np.degrees(angle_rad)
        return (degrees >= self.min_angle_deg) & (degrees <= self.max_angle_deg)


# recipe field -> where a fit run sets it
RECIPE_SOURCES = {
    "image_size": "data.render.image_size",
    "supersample": "data.render.supersample",
    "fov_deg": "data.render.fov_deg",
    "centering": "data.pair.centering",
    "object_size": "data.pair.object_size",
    "mask_background": "data.pair.mask_background",
}


class RecipeError(ValueError):
    """Images prepared otherwise than the model was trained on."""


@dataclass(frozen=True)
class InputRecipe:
    """Image size (px, fed to the network), supersample (the render is ``image_size *
    supersample`` px, area-reduced after centering), the camera's field of view (deg), centering
    and its object size (sqrt of the mask area as a fraction of the image side), and whether the
    background is blacked out."""

    image_size: int
    supersample: int
    fov_deg: float
    centering: bool
    object_size: float
    mask_background: bool

    @classmethod
    def of(cls, render: RenderConfig, pair: PairConfig) -> "InputRecipe":
        return cls(
            image_size=render.image_size,
            supersample=render.supersample,
            fov_deg=render.fov_deg,
            centering=pair.centering,
            object_size=pair.object_size,
            mask_background=pair.mask_background,
        )

    def check(self, other: "InputRecipe", what: str, trained: str = "the checkpoint") -> None:
        """Raise naming every field where ``other`` (the recipe of ``what``) differs from this
        one, the recipe ``trained`` was trained on."""
        mine, theirs = asdict(self), asdict(other)
        wrong = [
            f"{RECIPE_SOURCES[key]}={theirs[key]!r} (trained with {mine[key]!r})"
            for key in mine
            if mine[key] != theirs[key]
        ]
        if wrong:
            raise RecipeError(
                f"{what} prepares images otherwise than {trained} was trained on: "
                f"{', '.join(wrong)}; use {trained}'s data settings"
            )

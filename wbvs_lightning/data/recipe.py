"""The input recipe of a model: everything about its images that must match between training,
evaluation and the servo camera."""

from dataclasses import asdict, dataclass

from ..sim.scene import RenderConfig
from .pairs import PairConfig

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

    def check(self, other: "InputRecipe", what: str) -> None:
        """Raise naming every field where ``other`` (the recipe of ``what``) differs."""
        mine, theirs = asdict(self), asdict(other)
        wrong = [
            f"{RECIPE_SOURCES[key]}={theirs[key]!r} (trained with {mine[key]!r})"
            for key in mine
            if mine[key] != theirs[key]
        ]
        if wrong:
            raise RecipeError(
                f"{what} prepares images otherwise than the checkpoint was trained on: "
                f"{', '.join(wrong)}; use the checkpoint's data settings"
            )

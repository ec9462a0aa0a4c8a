"""Object masks from a trained segmenter, where no simulator gives them: the servo loop's, the
fine stages' and the Python API's masks on a real camera."""

from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from .models import SegmentationModule
from .runs import load_segmenter
from .views import images_to_tensor, reduce_rgb

MIN_OBJECT_FRACTION = 0.0005  # of the image: less of the object than this is not seen
KEEP_FRACTION = 0.2  # of the largest piece: smaller pieces are stray pixels, not the object


class MaskPredictor:
    """A segmenter of ``objects`` turned into one object's mask per image.

    A mask is the object's class where it wins the segmenter's per-pixel argmax (its margin
    over the other classes upsampled bilinearly to the image), kept only in connected pieces
    of at least ``keep_fraction`` of the largest one (an occluder may cut the object in two;
    stray pixels elsewhere are another object's); under ``min_fraction`` of the image, the
    object is not seen and the mask is empty.
    """

    def __init__(
        self,
        module: SegmentationModule,
        min_fraction: float = MIN_OBJECT_FRACTION,
        keep_fraction: float = KEEP_FRACTION,
    ) -> None:
        self.module = module.eval()
        self.min_fraction, self.keep_fraction = min_fraction, keep_fraction

    @classmethod
    def load(cls, checkpoint: str | Path) -> "MaskPredictor":
        return cls(load_segmenter(checkpoint))

    @property
    def objects(self) -> list[str]:
        return list(self.module.objects)

    def check_objects(self, object_ids: list[str], what: str) -> None:
        """``ValueError`` unless the segmenter knows every one of ``object_ids``."""
        unknown = [o for o in object_ids if o not in self.module.objects]
        if unknown:
            raise ValueError(
                f"the segmenter was trained on {self.objects}, not on {unknown} ({what}): "
                "train one on these objects (fit -c sweeps/segment.yaml --data.objects=[...])"
            )

    @property
    def device(self) -> torch.device:
        return next(self.module.parameters()).device

    def masks(self, images: np.ndarray, object_id: str) -> np.ndarray:
        """bool masks ``(B, H, W)`` of ``object_id`` in uint8 RGB ``(B, H, W, 3)``: where its
        logit beats every other class's, the margin upsampled bilinearly to the images (one
        channel rather than all)."""
        self.check_objects([object_id], "the object to segment")
        label = self.module.objects.index(object_id) + 1
        height, width = images.shape[1:3]
        inputs = images_to_tensor(reduce_rgb(images, self.module.image_size)).to(self.device)
        with torch.no_grad():
            logits = self.module(inputs)
            others = torch.cat([logits[:, :label], logits[:, label + 1 :]], 1)
            margin = logits[:, label : label + 1] - others.amax(1, keepdim=True)
            if margin.shape[-2:] != (height, width):
                margin = F.interpolate(margin, size=(height, width), mode="bilinear")
            found = (margin[:, 0] > 0).cpu().numpy()
        return np.stack([self._clean(mask) for mask in found])

    def mask(self, image: np.ndarray, object_id: str) -> np.ndarray:
        """bool mask ``(H, W)`` of ``object_id`` in one uint8 RGB image ``(H, W, 3)``."""
        return self.masks(np.asarray(image)[None], object_id)[0]

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        if mask.sum() < self.min_fraction * mask.size:
            return np.zeros_like(mask)
        count, pieces, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
        if count <= 2:
            return mask
        areas = stats[1:, cv2.CC_STAT_AREA]
        kept = np.flatnonzero(areas >= self.keep_fraction * areas.max()) + 1
        return np.isin(pieces, kept)

"""Object masks from a trained segmenter, where no simulator gives them: the servo loop's, the
fine stages' and the Python API's masks on a real camera."""

from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from .geometry import depth_to_plane, plane_depth
from .models import SegmentationModule
from .runs import load_segmenter
from .views import images_to_tensor, reduce_rgb

MIN_OBJECT_FRACTION = 0.0005  # of the image: less of the object than this is not seen
KEEP_FRACTION = 0.2  # of the largest piece: smaller pieces are stray pixels, not the object
SUPPORT_TOLERANCE_M = 0.005  # this near the support plane's depth, or behind it, is not the object
SUPPORT_OUTLINE_PX = 2  # of the mask's own outline kept around what stands off the support


def off_support(
    mask: np.ndarray,
    depth: np.ndarray,
    tolerance_m: float = SUPPORT_TOLERANCE_M,
    outline_px: int = SUPPORT_OUTLINE_PX,
) -> np.ndarray:
    """``mask`` ``(H, W)`` bool without the pixels on or behind the surface the object stands
    on: the plane most of the depth ``(H, W)`` (m, 0: none) outside the mask lies on
    (``geometry.depth_to_plane``: the table of a tabletop view). A pixel whose depth is within
    ``tolerance_m`` of the plane's, or beyond it, is the table, a shadow on it or the floor past
    its edge: an object resting on the table lies in front of it. The mask's pixels within
    ``outline_px`` of what stands off the plane stay: the object's rim and the segmenter's own
    outline, which the loop was tuned on; what the segmenter took for the object further out
    goes. Unchanged where no such plane is found (or no pixel has depth), and where most of the
    mask lies behind the plane: that is a distractor's face between the camera and the object,
    not its support. The plane is the whole view's, not the mask's surroundings': a mask that
    covers a sliver of the object has the rest of the object around it."""
    if not mask.any():
        return mask
    plane = depth_to_plane(depth, ~mask, tolerance_m)
    if plane is None:
        return mask
    rows, columns = np.nonzero(mask)
    z = depth[rows, columns]
    support, seen = plane_depth(plane, rows, columns), z > 0
    if 2 * (seen & (z > support + tolerance_m)).sum() > len(z):
        return mask  # mostly behind it: the plane is a face in front of the object
    on_support = seen & (z > support - tolerance_m)
    kept = np.zeros_like(mask)
    kept[rows[~on_support], columns[~on_support]] = True
    if outline_px > 0:
        reach = np.ones((2 * outline_px + 1, 2 * outline_px + 1), np.uint8)
        kept |= mask & (cv2.dilate(kept.astype(np.uint8), reach) > 0)
    return kept


class MaskPredictor:
    """A segmenter of ``objects`` turned into one object's mask per image.

    A mask is the object's class where it wins the segmenter's per-pixel argmax (its margin
    over the other classes upsampled bilinearly to the image). Given the images' depth, the
    pixels on or behind the surface the object stands on are dropped (``off_support``, within
    ``support_tolerance_m``; ``None``: never): a segmenter trained on one renderer takes the
    soft shadows and bounced light of another for the object. What is left is kept only in
    connected pieces of at least ``keep_fraction`` of the largest one (an occluder may cut the
    object in two; stray pixels elsewhere are another object's); under ``min_fraction`` of
    the image, the object is not seen and the mask is empty.
    """

    def __init__(
        self,
        module: SegmentationModule,
        min_fraction: float = MIN_OBJECT_FRACTION,
        keep_fraction: float = KEEP_FRACTION,
        support_tolerance_m: float | None = SUPPORT_TOLERANCE_M,
    ) -> None:
        if support_tolerance_m is not None and support_tolerance_m <= 0:
            raise ValueError(
                f"support_tolerance_m={support_tolerance_m} must be positive (null, or None in "
                "Python: keep the pixels on the support surface)"
            )
        self.module = module.eval()
        self.min_fraction, self.keep_fraction = min_fraction, keep_fraction
        self.support_tolerance_m = support_tolerance_m

    @classmethod
    def load(
        cls, checkpoint: str | Path, support_tolerance_m: float | None = SUPPORT_TOLERANCE_M
    ) -> "MaskPredictor":
        return cls(load_segmenter(checkpoint), support_tolerance_m=support_tolerance_m)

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

    def masks(
        self, images: np.ndarray, object_id: str, depths: np.ndarray | None = None
    ) -> np.ndarray:
        """bool masks ``(B, H, W)`` of ``object_id`` in uint8 RGB ``(B, H, W, 3)``: where its
        logit beats every other class's, the margin upsampled bilinearly to the images (one
        channel rather than all); with ``depths`` ``(B, H, W)`` (m, 0: none), off the support
        surface."""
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
        if depths is not None and self.support_tolerance_m is not None:
            tolerance = self.support_tolerance_m
            found = [off_support(m, d, tolerance) for m, d in zip(found, depths, strict=True)]
        return np.stack([self._clean(mask) for mask in found])

    def mask(
        self, image: np.ndarray, object_id: str, depth: np.ndarray | None = None
    ) -> np.ndarray:
        """bool mask ``(H, W)`` of ``object_id`` in one uint8 RGB image ``(H, W, 3)`` (off the
        support surface given its ``depth`` ``(H, W)``)."""
        depths = None if depth is None else np.asarray(depth)[None]
        return self.masks(np.asarray(image)[None], object_id, depths)[0]

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        if mask.sum() < self.min_fraction * mask.size:
            return np.zeros_like(mask)
        count, pieces, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
        if count <= 2:
            return mask
        areas = stats[1:, cv2.CC_STAT_AREA]
        kept = np.flatnonzero(areas >= self.keep_fraction * areas.max()) + 1
        return np.isin(pieces, kept)

"""The Python API: a trained model as a relative-pose estimator for images from any pinhole
camera, for use outside the servo benchmark (``load(checkpoint)``); with a segmenter
(``load(checkpoint, segmenter=...)``) it finds the object's masks itself.

Conventions (``docs/conventions.md``): ``T_a_b`` ``(4, 4)`` maps points of frame ``b`` into
frame ``a``; cameras are OpenCV (x right, y down, z forward; pixel centres at ``+0.5``); ``K`` is
the OpenCV intrinsics of the images passed.
"""

import math
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from .geometry import (
    centred_pose_to_transform,
    intrinsics_from_fov,
    pose7_to_transform,
    transforms_to_mean,
)
from .masks import MaskPredictor
from .models import RelativePoseModule
from .recipe import PairConfig, RenderConfig
from .runs import load_run
from .views import check_rolls, match_light, prepare_views, reduce_to_focal

Array = np.ndarray | Tensor


MIN_IMAGE_PX = 16


def to_numpy(value) -> np.ndarray:
    return np.asarray(value.detach().cpu() if isinstance(value, Tensor) else value)


def batched_images(images: Array) -> np.ndarray:
    """``(B, H, W, 3)`` uint8 from ``(H, W, 3)``, ``(B, H, W, 3)`` or torch ``(B, 3, H, W)`` /
    ``(3, H, W)`` images: uint8 (or another integer type holding 0-255), or float in [0, 1].
    Float images above 1 (0-255 values in a float array), NaN or inf are refused."""
    if isinstance(images, Tensor):
        images = images.detach().cpu()
        if images.shape[-1] != 3 and images.ndim >= 3 and images.shape[-3] == 3:
            images = images.movedim(-3, -1)
        images = images.numpy()
    images = np.asarray(images)
    if images.ndim not in (3, 4) or images.shape[-1] != 3:
        raise ValueError(f"images of shape {images.shape}: need (H, W, 3) or (B, H, W, 3) RGB")
    if min(images.shape[-3:-1]) < MIN_IMAGE_PX:
        height, width = images.shape[-3:-1]
        raise ValueError(
            f"images of {width}x{height} px: need at least {MIN_IMAGE_PX} px a side, the object "
            "seen in them"
        )
    kind = images.dtype.kind
    if kind not in "fiu":
        raise ValueError(f"images of dtype {images.dtype}: pass uint8 RGB or floats in [0, 1]")
    if kind == "f" and not np.isfinite(images).all():
        raise ValueError(
            "images hold NaN or inf values: pass finite RGB (uint8, or floats in [0, 1])"
        )
    if images.dtype == np.uint8:  # the renderer's and a camera's kind: nothing to check
        return images if images.ndim == 4 else images[None]
    low, high = (float(images.min()), float(images.max())) if images.size else (0.0, 0.0)
    if kind == "f" and (low < -1e-6 or high > 1 + 1e-6):
        raise ValueError(
            f"float images must lie in [0, 1] (these span {low:g}..{high:g}): divide 0-255 "
            "values by 255, or pass them as uint8"
        )
    if kind in "iu" and (low < 0 or high > 255):
        raise ValueError(f"integer images must hold 0-255 (these span {low:g}..{high:g})")
    if kind == "f":
        images = np.clip(np.rint(images.astype(np.float64) * 255), 0, 255).astype(np.uint8)
    return (images if images.ndim == 4 else images[None]).astype(np.uint8, copy=False)


def checked_intrinsics(K: Array, images: np.ndarray) -> Tensor:
    """``(B, 3, 3)`` float32 of a pinhole ``K`` ``(3, 3)`` / ``(B, 3, 3)`` for ``images``
    ``(B, H, W, 3)``; ``ValueError`` for anything else (a NaN, a zero or negative focal length,
    skew, a last row other than ``[0, 0, 1]``, a principal point outside the images)."""
    matrix = to_numpy(K)
    if matrix.dtype.kind not in "fiu" or matrix.shape not in ((3, 3), (len(images), 3, 3)):
        raise ValueError(
            f"K of shape {matrix.shape} and dtype {matrix.dtype}: pass one (3, 3) pinhole "
            f"matrix, or one per image ({len(images)}, 3, 3)"
        )
    matrix = np.broadcast_to(matrix.astype(np.float64), (len(images), 3, 3))
    height, width = images.shape[1:3]
    pinhole = np.isfinite(matrix).all() and (matrix[:, 0, 0] > 0).all()
    pinhole = pinhole and (matrix[:, 1, 1] > 0).all()
    pinhole = pinhole and np.allclose(matrix[:, 2], [0, 0, 1]) and np.allclose(matrix[:, 1, 0], 0)
    pinhole = pinhole and np.allclose(matrix[:, 0, 1], 0)
    if not pinhole:
        raise ValueError(
            "K must be a finite pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with "
            f"fx, fy > 0 (got {matrix[0].tolist()})"
        )
    cx, cy = matrix[:, 0, 2], matrix[:, 1, 2]
    if not ((cx > 0) & (cx < width) & (cy > 0) & (cy < height)).all():
        raise ValueError(
            f"K's principal point ({cx[0]:g}, {cy[0]:g}) lies outside the {width}x{height} "
            "images: pass the K of these images (K_b for a second image of another size)"
        )
    return torch.from_numpy(matrix.astype(np.float32))


def _distances(distance: float | Array, count: int) -> Tensor:
    """``(count,)`` float64 of a finite positive distance (metres), one or one per pair."""
    values = to_numpy(distance)
    if values.dtype.kind not in "fiu" or values.shape not in ((), (1,), (count,)):
        raise ValueError(
            f"distance {distance!r}: pass a positive number of metres (one, or one per pair)"
        )
    values = values.astype(np.float64)
    if not (np.isfinite(values) & (values > 0)).all():
        raise ValueError(
            f"distance {distance!r} must be finite and > 0 (metres from the camera to the "
            "object's centre, e.g. the median depth over the mask)"
        )
    return torch.from_numpy(np.broadcast_to(values, (count,)).copy())


def _rigid(T: Array) -> Tensor:
    """``(..., 4, 4)`` float64 of a rigid transform; ``ValueError`` otherwise."""
    matrix = to_numpy(T)
    rigid = matrix.dtype.kind in "fiu" and matrix.shape[-2:] == (4, 4) and matrix.ndim in (2, 3)
    if rigid:
        matrix = matrix.astype(np.float64)
        rotation = matrix[..., :3, :3]
        rigid = np.isfinite(matrix).all() and np.allclose(matrix[..., 3, :], [0, 0, 0, 1])
        rigid = rigid and np.allclose(
            rotation @ np.swapaxes(rotation, -1, -2), np.eye(3), atol=1e-4
        )
        rigid = rigid and (np.linalg.det(rotation) > 0).all()
    if not rigid:
        raise ValueError(
            "T_world_cam must be a rigid (4, 4) or (B, 4, 4) transform: a rotation, a "
            "translation and the last row [0, 0, 0, 1]"
        )
    return torch.from_numpy(matrix)


def batched_masks(masks: Array, images: np.ndarray) -> np.ndarray:
    """``(B, H, W)`` bool from masks of the images' height and width, ``(H, W)`` for one
    image; bool, or numbers that are all 0 or 1."""
    masks = to_numpy(masks)
    count, height, width = images.shape[:3]
    fits = masks.shape == (count, height, width) or (count == 1 and masks.shape == (height, width))
    if not fits:
        raise ValueError(
            f"masks of shape {masks.shape} do not match images {images.shape}: a mask has its "
            f"image's height and width, ({height}, {width}), one per image"
        )
    if masks.dtype != bool:
        values = np.unique(masks) if masks.dtype.kind in "iuf" else None
        if values is None or not np.isin(values, (0, 1)).all():
            shown = "" if values is None else f", these hold {values[:4].tolist()}"
            raise ValueError(f"masks of dtype {masks.dtype}: pass bool, or 0 and 1{shown}")
    return masks.reshape(count, height, width).astype(bool)


class PoseEstimator:
    """A trained model (``ours``, ``rpr`` or ``abs``) with the input recipe it was trained on.

    Images of any size and intrinsics are warped into the training camera (exact for a pinhole
    camera), centred on the object's mask when the model was trained centred, and reduced to
    the training image size, as in training; the answer is turned back into the cameras of the
    images passed. With a ``segmenter``, a mask left out (``None``) is the segmenter's mask of
    ``object_id`` in that image. With ``match_light``, the first image of a pair is first
    brought to the second's light (``match_light``: one gain a colour channel). With ``rolls``
    > 1 (a centred model), the first image's estimate is the mean over that many copies of its
    centred view rolled about the virtual camera's axis (``transform_over_rolls``): the model
    was trained on every roll, so each copy is a fresh draw of its error. ``objects``: the
    model's training objects (``load`` gives them), which an ``object_id`` must be one of.
    """

    def __init__(
        self,
        model: RelativePoseModule,
        render: RenderConfig,
        pair: PairConfig,
        segmenter: MaskPredictor | None = None,
        match_light: bool = True,
        rolls: int = 1,
        objects: list[str] | None = None,
    ) -> None:
        check_rolls(rolls, pair)
        self.objects = objects
        self.model = model.eval()
        self.render = render
        self.pair = pair
        self.segmenter = segmenter
        self.match_light = match_light
        self.rolls = rolls

    def mask(self, image: Array, object_id: str | None) -> np.ndarray:
        """The segmenter's bool mask ``(H, W)`` / ``(B, H, W)`` of ``object_id`` in RGB
        images (as ``relative_pose`` takes them)."""
        rgb = batched_images(image)
        if self.segmenter is None:
            raise ValueError(
                "no mask was given and no segmenter is loaded: pass the object's masks, or load "
                "the model with a segmenter (load(ckpt, segmenter=<a fit -c sweeps/segment.yaml "
                "checkpoint>)) and give object_id"
            )
        if object_id is None:
            raise ValueError(
                f"no mask was given: give object_id, which of {self.segmenter.objects} to segment"
            )
        masks = self.segmenter.masks(rgb, object_id)
        return masks[0] if np.ndim(image) == 3 else masks

    def _check_object(self, object_id: str | None) -> None:
        """``ValueError`` for an ``object_id`` that the segmenter (or, without one, the model)
        was not trained on."""
        if object_id is None:
            return
        if self.segmenter is not None:
            self.segmenter.check_objects([object_id], "object_id")
        elif self.objects is not None and object_id not in self.objects:
            raise ValueError(f"object_id={object_id!r} is not one of the model's {self.objects}")

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def to(self, device: str | torch.device) -> "PoseEstimator":
        self.model.to(device)
        if self.segmenter is not None:
            self.segmenter.module.to(device)
        return self

    def prepare(
        self, images: Array, masks: Array, K: Array | None = None, rolls: int = 1
    ) -> dict[str, Tensor]:
        """The model's input of a batch of views (``prepare_views``): ``K`` ``(3, 3)`` or
        ``(B, 3, 3)`` of the images; ``None``: the training camera's (vertical) field of view at
        the images' size. Images of a longer focal length (in pixels) than the training renders
        are first area-averaged to it, as a render at that resolution would be. ``rolls``: each
        view that many times, rolled (``prepare_views``)."""
        rgb = batched_images(images)
        mask = batched_masks(masks, rgb)
        if K is None:
            height, width = rgb.shape[1:3]
            K = intrinsics_from_fov(math.radians(self.render.fov_deg), width, height)
        K = checked_intrinsics(K, rgb)
        views = [
            reduce_to_focal(rgb[i], mask[i], K[i], float(self.render.render_K[0, 0]))
            for i in range(len(rgb))
        ]
        shapes = {view[0].shape for view in views}
        groups = [views] if len(shapes) == 1 else [[view] for view in views]
        prepared = [
            prepare_views(
                np.stack([view[0] for view in group]),
                np.stack([view[1] for view in group]),
                np.broadcast_to(np.eye(4, dtype=np.float32), (len(group), 4, 4)),
                self.render,
                self.pair,
                torch.stack([view[2] for view in group]),
                rolls,
            )
            for group in groups
        ]
        return {
            key: torch.cat([part[key] for part in prepared]).to(self.device) for key in prepared[0]
        }

    def embed(self, prepared: dict[str, Tensor]) -> dict[str, Tensor]:
        """``prepared`` with the images' ``features``, for a model that embeds images one by
        one (so a servo loop embeds its fixed target once)."""
        if hasattr(self.model, "pose_from_features") and "features" not in prepared:
            with torch.no_grad():
                prepared = {**prepared, "features": self.model.features(prepared["image"])}
        return prepared

    def pose_between(self, src: dict[str, Tensor], tar: dict[str, Tensor]) -> Tensor:
        """The model's ``p`` ``(B, 7)`` float64 (on the CPU) from two ``prepare``d batches."""
        if hasattr(self.model, "pose_from_features"):
            src, tar = self.embed(src), self.embed(tar)
            with torch.no_grad():
                pose = self.model.pose_from_features(src["features"], tar["features"])
        else:
            batch = {"image_src": src["image"], "image_tar": tar["image"]}
            with torch.no_grad():
                pose = self.model.predict_pose(batch)
        return pose.double().cpu()

    def transform_between(
        self,
        pose: Tensor,
        src: dict[str, Tensor],
        tar: dict[str, Tensor],
        distance_src: Tensor,
    ) -> Tensor:
        """``T_src_tar`` ``(B, 4, 4)`` float64 of the real cameras from the model's ``p``;
        ``distance_src`` ``(B,)``: metres from the source camera to the object's centre (only a
        centred model needs it, to place the object)."""
        if not self.pair.centering:
            return pose7_to_transform(pose)
        return centred_pose_to_transform(
            pose,
            src["centering"].double().cpu(),
            tar["centering"].double().cpu(),
            src["scale"].double().cpu(),
            tar["scale"].double().cpu(),
            distance_src.double(),
        )

    def transform_over_rolls(
        self, src: dict[str, Tensor], tar: dict[str, Tensor], distance_src: Tensor
    ) -> Tensor:
        """``T_src_tar`` ``(B, 4, 4)`` float64 of the real cameras, ``src`` prepared with
        ``rolls`` copies a view and ``tar`` with one: each copy's estimate turned back into the
        unrolled camera (``transform_between``), then their mean (``transforms_to_mean``)."""
        if self.rolls == 1:
            return self.transform_between(self.pose_between(src, tar), src, tar, distance_src)
        tar = {key: value.repeat_interleave(self.rolls, 0) for key, value in tar.items()}
        distance = distance_src.repeat_interleave(self.rolls)
        transforms = self.transform_between(self.pose_between(src, tar), src, tar, distance)
        return transforms_to_mean(transforms.unflatten(0, (-1, self.rolls)))

    def relative_pose(
        self,
        image_a: Array,
        mask_a: Array | None,
        image_b: Array,
        mask_b: Array | None,
        K: Array | None = None,
        distance_a: float | Array = 1.0,
        K_b: Array | None = None,
        object_id: str | None = None,
    ) -> Array:
        """``T_a_b``: the pose of camera ``b`` in camera ``a``'s frame, ``(4, 4)`` or
        ``(B, 4, 4)`` float64 (numpy unless torch images were passed).

        ``image_*``: RGB ``(H, W, 3)`` / ``(B, H, W, 3)`` uint8 or float in [0, 1] (torch
        ``(B, 3, H, W)`` too), ``mask_*`` bool ``(H, W)`` / ``(B, H, W)``: the object's pixels.
        ``K`` (and ``K_b``, default ``K``): the OpenCV intrinsics; ``None``: the training
        camera's field of view. ``distance_a``: metres from camera ``a`` to the object's centre
        (e.g. the median depth over ``mask_a``); from images alone a centred model's
        translation is known up to this scale, so the default 1 gives it in those units.
        ``mask_*`` ``None``: the segmenter's mask of ``object_id`` (see ``load``).
        """
        arguments = (image_a, mask_a, image_b, mask_b, K, distance_a, K_b, object_id)
        return _like(self._relative(*arguments), image_a)

    def _relative(
        self, image_a, mask_a, image_b, mask_b, K, distance_a, K_b=None, object_id=None
    ) -> Tensor:
        rgb_a, rgb_b = batched_images(image_a), batched_images(image_b)
        if len(rgb_a) != len(rgb_b):
            raise ValueError(
                f"{len(rgb_a)} images a against {len(rgb_b)} images b: pass one image b for each "
                "image a"
            )
        self._check_object(object_id)
        mask_a = batched_masks(self.mask(rgb_a, object_id) if mask_a is None else mask_a, rgb_a)
        mask_b = batched_masks(self.mask(rgb_b, object_id) if mask_b is None else mask_b, rgb_b)
        if self.match_light:
            rgb_a = match_light(rgb_a, mask_a, rgb_b, mask_b)
        (height_a, width_a), (height_b, width_b) = rgb_a.shape[1:3], rgb_b.shape[1:3]
        if K is not None and K_b is None and (height_a, width_a) != (height_b, width_b):
            raise ValueError(
                f"the images are {width_a}x{height_a} and {width_b}x{height_b} px, so one K "
                "cannot be both cameras': pass K_b, the intrinsics of image b"
            )
        src = self.prepare(rgb_a, mask_a, K, self.rolls)
        tar = self.prepare(rgb_b, mask_b, K if K_b is None else K_b)
        return self.transform_over_rolls(src, tar, _distances(distance_a, len(rgb_a)))

    def next_camera_pose(
        self,
        image: Array,
        mask: Array | None,
        target_image: Array,
        target_mask: Array | None,
        T_world_cam: Array,
        distance: float | Array,
        K: Array | None = None,
        object_id: str | None = None,
    ) -> Array:
        """Where the camera should go to see the target view: ``T_world_cam @ T_cam_target``,
        ``(4, 4)`` / ``(B, 4, 4)`` float64, for a control loop that moves a fraction of the way
        each step. ``T_world_cam``: the current camera pose (OpenCV axes); ``distance``: metres
        to the object's centre (the median depth over ``mask``); the rest as ``relative_pose``.
        """
        T_world_cam = _rigid(T_world_cam)
        arguments = (image, mask, target_image, target_mask, K, distance, None, object_id)
        T_cam_target = self._relative(*arguments)
        return _like(T_world_cam @ T_cam_target, image)


def _like(transform: Tensor, images: Array) -> Array:
    """``transform`` as the kind (numpy / torch) and batching of ``images``."""
    batched = np.ndim(images) == 4
    result = transform if batched else transform[0]
    return result if isinstance(images, Tensor) else result.numpy()


def load(
    checkpoint: str | Path,
    segmenter: str | Path | None = None,
    match_light: bool = True,
    rolls: int = 1,
) -> PoseEstimator:
    """The model of a ``fit`` checkpoint as a ``PoseEstimator`` (on the CPU; ``.to("cuda")``);
    ``segmenter``: a checkpoint of ``fit -c sweeps/segment.yaml`` trained on (at least) the
    model's objects, which then finds the masks left out; ``match_light``: bring each first
    image to its pair's second image's light (``match_light``); ``rolls``: the mean over that
    many rolled copies of the first image (``PoseEstimator``; a centred model only)."""
    run = load_run(checkpoint)
    masks = None
    if segmenter is not None:
        masks = MaskPredictor.load(segmenter)
        masks.check_objects(run.objects, f"the objects of the pose model {checkpoint}")
    return PoseEstimator(run.model, run.render, run.pair, masks, match_light, rolls, run.objects)

"""Captured views in the ``transforms.json`` convention of nerfstudio / instant-ngp: one folder
per object, read as a view source (``data.mode: folder``) and written by ``export-views``.

A folder holds ``transforms.json`` with ``frames[]``, each with ``file_path`` (RGB image),
``mask_path`` (object pixels non-zero) and ``transform_matrix`` (4 x 4 camera-to-world in the
OpenGL convention: x right, y up, z backwards), and the intrinsics ``fl_x``, ``fl_y``, ``cx``,
``cy``, ``w``, ``h`` in pixels (at the top level or per frame; ``cx = w / 2`` is the image
centre: pixel centres at ``+0.5``, as in ``docs/conventions.md``). Paths are relative to the
folder. Poses are converted to this project's OpenCV camera (``T_world_cam``).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..files import check_writable
from ..recipe import PairConfig, RenderConfig
from ..sim.assets import load_objects
from .pairs import draw_pair_indices
from .sources import ViewBank, check_memory, prepare_compact

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])  # flips y and z; its own inverse
INTRINSICS = ("fl_x", "fl_y", "cx", "cy", "w", "h")


class ViewFolderError(ValueError):
    """A views folder that cannot be read: the message names the file and the fix."""


@dataclass
class FolderViews:
    """The views of one folder: ``rgb`` uint8 ``(N, H, W, 3)``, ``mask`` bool ``(N, H, W)``,
    ``T_world_cam`` float32 ``(N, 4, 4)`` (OpenCV camera), ``K`` float32 ``(N, 3, 3)``."""

    name: str
    rgb: np.ndarray
    mask: np.ndarray
    T_world_cam: np.ndarray
    K: np.ndarray

    def __len__(self) -> int:
        return len(self.rgb)

    def subset(self, indices: np.ndarray) -> "FolderViews":
        return FolderViews(
            self.name,
            self.rgb[indices],
            self.mask[indices],
            self.T_world_cam[indices],
            self.K[indices],
        )


def _intrinsics(frame: dict, top: dict, where: str) -> tuple[np.ndarray, tuple[int, int]]:
    """``K`` ``(3, 3)`` and the image's ``(h, w)``."""
    values = {key: frame.get(key, top.get(key)) for key in INTRINSICS}
    missing = [key for key, value in values.items() if value is None]
    if missing:
        raise ViewFolderError(f"{where}: no {missing} (give them at the top level or per frame)")
    return np.array(
        [[values["fl_x"], 0, values["cx"]], [0, values["fl_y"], values["cy"]], [0, 0, 1]],
        np.float32,
    ), (int(values["h"]), int(values["w"]))


def _rigid(matrix, where: str) -> np.ndarray:
    transform = np.asarray(matrix, dtype=np.float64)
    if transform.shape != (4, 4) or not np.isfinite(transform).all():
        raise ViewFolderError(f"{where}: transform_matrix must be a finite 4 x 4 matrix")
    rotation = transform[:3, :3]
    if (
        not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3)
        or np.linalg.det(rotation) < 0
        or not np.allclose(transform[3], [0, 0, 0, 1], atol=1e-6)
    ):
        raise ViewFolderError(
            f"{where}: transform_matrix is not a rigid camera-to-world pose (rotation and "
            "translation, last row 0 0 0 1; no scale or shear): rescale the scene in the "
            "translations, not the rotations"
        )
    return transform


def _image(path: Path, where: str) -> np.ndarray:
    if not path.is_file():
        raise ViewFolderError(f"{where}: {path} not found")
    try:
        return np.asarray(Image.open(path))
    except OSError as error:
        raise ViewFolderError(f"{where}: {path} is not a readable image ({error})") from None


def read_views_folder(folder: str | Path) -> FolderViews:
    """Read and check one folder; ``ViewFolderError`` says what is wrong."""
    folder = Path(folder)
    index = folder / "transforms.json"
    if not index.is_file():
        raise ViewFolderError(
            f"{index} not found: a views folder holds transforms.json (nerfstudio convention; "
            "export-views writes one)"
        )
    try:
        content = json.loads(index.read_text())
    except json.JSONDecodeError as error:
        raise ViewFolderError(f"{index} is not JSON: {error}") from None
    frames = content.get("frames") or []
    if len(frames) < 2:
        raise ViewFolderError(f"{index} has {len(frames)} frame(s): a pair needs at least 2 views")
    rgbs, masks, poses, Ks = [], [], [], []
    for number, frame in enumerate(frames):
        where = f"{index} frame {number}"
        for key in ("file_path", "mask_path", "transform_matrix"):
            if key not in frame:
                raise ViewFolderError(f"{where}: no {key!r}")
        K, (height, width) = _intrinsics(frame, content, where)
        rgb = _image(folder / frame["file_path"], where)
        mask = _image(folder / frame["mask_path"], where)
        if rgb.ndim == 2:
            rgb = np.repeat(rgb[..., None], 3, -1)
        rgb = rgb[..., :3].astype(np.uint8)
        mask = (mask[..., 0] if mask.ndim == 3 else mask) > 0
        if rgb.shape[:2] != (height, width) or mask.shape != (height, width):
            raise ViewFolderError(
                f"{where}: image {rgb.shape[:2]} and mask {mask.shape} must both be h x w = "
                f"{height} x {width}"
            )
        if rgbs and rgb.shape != rgbs[0].shape:
            raise ViewFolderError(
                f"{where}: {rgb.shape[:2]} differs from frame 0's {rgbs[0].shape[:2]}: the views"
                " of one folder share one image size"
            )
        if not mask.any():
            raise ViewFolderError(f"{where}: the mask {frame['mask_path']} is empty")
        T_world_gl = _rigid(frame["transform_matrix"], where)
        rgbs.append(rgb)
        masks.append(mask)
        poses.append((T_world_gl @ OPENGL_TO_OPENCV).astype(np.float32))
        Ks.append(K)
    return FolderViews(folder.name, np.stack(rgbs), np.stack(masks), np.stack(poses), np.stack(Ks))


def write_views_folder(
    folder: str | Path,
    rgb: np.ndarray,
    mask: np.ndarray,
    T_world_cam: np.ndarray,
    K: np.ndarray,
) -> Path:
    """Write ``N`` views (``rgb`` ``(N, H, W, 3)`` uint8, ``mask`` ``(N, H, W)`` bool,
    ``T_world_cam`` ``(N, 4, 4)`` OpenCV, one ``K`` ``(3, 3)``) as PNGs and ``transforms.json``."""
    folder = Path(folder)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    (folder / "masks").mkdir(exist_ok=True)
    height, width = mask.shape[1:]
    frames = []
    for number in range(len(rgb)):
        name = f"{number:05d}.png"
        Image.fromarray(np.asarray(rgb[number])).save(folder / "images" / name)
        Image.fromarray(np.asarray(mask[number]).astype(np.uint8) * 255).save(
            folder / "masks" / name
        )
        T_world_gl = np.asarray(T_world_cam[number], np.float64) @ OPENGL_TO_OPENCV
        frames.append(
            {
                "file_path": f"images/{name}",
                "mask_path": f"masks/{name}",
                "transform_matrix": T_world_gl.tolist(),
            }
        )
    content = {
        "camera_model": "OPENCV",
        "fl_x": float(K[0, 0]),
        "fl_y": float(K[1, 1]),
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "w": int(width),
        "h": int(height),
        "frames": frames,
    }
    (folder / "transforms.json").write_text(json.dumps(content, indent=1))
    return folder


class FolderSource:
    """Views read from folders, one per object, as a source of pairs (the interface of
    ``ViewBank`` that ``PairDataset`` uses with ``precompute_views``): each view is prepared
    from its own intrinsics into the training camera."""

    def __init__(self, views: list[FolderViews], render: RenderConfig) -> None:
        self.views = views
        self.objects = [v.name for v in views]
        self.render_config = render

    def build(self, progress: bool = True) -> "FolderSource":
        return self

    def prepare(self, config: PairConfig) -> list[dict[str, torch.Tensor]]:
        check_memory(sum(len(v) for v in self.views), self.render_config.image_size)
        return [
            prepare_compact(v.rgb, v.mask, v.T_world_cam, self.render_config, config, v.K)
            for v in self.views
        ]

    def light_of(self, view_index: int) -> int:
        """-1: captured views are lit as they were; every pair of them is used."""
        return -1

    def draw_pair_indices(
        self,
        object_index: int,
        config: PairConfig,
        rng: np.random.Generator,
        anchor_views: int = 0,
    ) -> tuple[int, int]:
        """Two distinct views of the object with a camera rotation in the pair's range; the
        source among the ``anchor_views`` anchors if given (``draw_pair_indices``)."""
        poses = self.views[object_index].T_world_cam
        return draw_pair_indices(poses, config, rng, anchor_views=anchor_views)


def split_views(views: FolderViews, eval_views: int, seed: int) -> dict[str, FolderViews]:
    """``train``, ``val`` and ``test`` views of one folder: a seeded permutation gives
    ``eval_views`` views each to val and test and the rest (at least 2) to train."""
    if len(views) < 2 * eval_views + 2:
        raise ViewFolderError(
            f"views folder {views.name} has {len(views)} views, too few for {eval_views} val and "
            f"{eval_views} test views and 2 to train on: lower data.eval_views_per_object"
        )
    order = np.random.default_rng([seed, 0xF01D]).permutation(len(views))
    return {
        "val": views.subset(order[:eval_views]),
        "test": views.subset(order[eval_views : 2 * eval_views]),
        "train": views.subset(order[2 * eval_views :]),
    }


def export_views(
    out: str | Path,
    object_ids: list[str],
    views_per_object: int,
    image_size: int,
    seed: int,
    asset_root: str | None,
    cache_dir: str | Path,
    overwrite: bool,
) -> list[Path]:
    """Render a bank of ``views_per_object`` views of each object (cached in ``cache_dir``) at
    ``image_size`` px and write it as one views folder per object under ``out``."""

    out = Path(out)
    check_writable(out, "--out")
    assets = load_objects(object_ids, asset_root)
    existing = [a.object_id for a in assets if (out / a.object_id).exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{out} already holds {existing} (pass --overwrite to replace them)")
    render = RenderConfig(image_size=image_size, supersample=1)
    bank = ViewBank(assets, render, views_per_object, seed, cache_dir).build()
    return [
        write_views_folder(
            out / asset.object_id,
            arrays["rgb"],
            arrays["mask"],
            arrays["T_world_cam"],
            render.render_K.numpy(),
        )
        for asset, arrays in zip(assets, bank.arrays, strict=True)
    ]

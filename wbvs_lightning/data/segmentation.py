"""Segmentation data: cluttered tabletop renders (``sim/clutter.py``) with per-pixel object
labels, rendered once into a cached, locked bank, and their LightningDataModule."""

import functools
import hashlib
import json
import os
from dataclasses import asdict
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from ..files import check_writable
from ..recipe import DEFAULT_OBJECTS
from ..sim.assets import ObjectAsset, available_objects, load_objects, resolve_asset_root
from ..sim.clutter import ClutterConfig, ClutterRenderer
from ..views import SIZE_MULTIPLE, input_size, reduce_rgb
from .appearance import AppearanceJitter, jitter_appearance
from .sources import _COMPLETE, available_memory_bytes, build_folder_once
from .workers import index_chunks, map_with_renderer, useful_workers

SEGMENTATION_BANK_VERSION = 1


def reduce_labels(labels: np.ndarray, size: int) -> np.ndarray:
    """uint8 labels ``(B, H, W)`` sampled at the input's pixel centres (``input_size``)."""
    height, width = labels.shape[1:3]
    shape = input_size(height, width, size)
    if shape == (height, width):
        return np.ascontiguousarray(labels)
    rows = ((np.arange(shape[0]) + 0.5) * height / shape[0]).astype(np.int64)
    columns = ((np.arange(shape[1]) + 0.5) * width / shape[1]).astype(np.int64)
    return np.ascontiguousarray(labels[:, rows][:, :, columns])


def _render_images(
    renderer: ClutterRenderer, indices: range, seed: int, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Images ``indices`` of a bank (image ``i`` shows object ``i mod objects``), reduced to
    ``size``: uint8 RGB ``(n, h, w, 3)`` and labels ``(n, h, w)``."""
    rgb, labels = [], []
    for index in indices:
        image = renderer.render(index % len(renderer.objects), image_rng(seed, index))
        rgb.append(image.rgb)
        labels.append(image.labels)
    return reduce_rgb(np.stack(rgb), size), reduce_labels(np.stack(labels), size)


def image_rng(seed: int, index: int) -> np.random.Generator:
    """Image ``index``'s random stream: each image is a function of ``(seed, index)`` alone, so
    any number of processes build the same bank."""
    return np.random.default_rng([seed, index, 0x5E6])


def other_objects(object_ids: list[str], asset_root: str | None = None) -> list[ObjectAsset]:
    """Every object of the asset root but ``object_ids``: the default distractor pool."""
    root = resolve_asset_root(asset_root)
    others = [o for o in available_objects(root) if o not in object_ids]
    return load_objects(others, asset_root) if others else []


class SegmentationBank:
    """``images`` cluttered renders (image ``i`` shows labelled object ``i mod objects``),
    reduced to ``image_size``, kept in ``cache_dir`` under a key of everything that sets them
    (objects and distractor pool with their mesh contents, clutter settings, size, count,
    seed), and built once (``build_folder_once``) by ``workers`` processes."""

    def __init__(
        self,
        objects: list[ObjectAsset],
        pool: list[ObjectAsset],
        clutter: ClutterConfig,
        image_size: int,
        images: int,
        seed: int,
        cache_dir: str | os.PathLike,
    ) -> None:
        self.objects, self.pool, self.clutter = objects, pool, clutter
        self.image_size, self.images, self.seed = image_size, images, seed
        content = {
            "version": SEGMENTATION_BANK_VERSION,
            "objects": [(o.object_id, o.digest) for o in objects],
            "pool": [(o.object_id, o.digest) for o in pool],
            "clutter": asdict(clutter),
            "image_size": image_size,
            "images": images,
            "seed": seed,
        }
        key = hashlib.sha1(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]
        self.path = Path(cache_dir).expanduser() / f"segbank-{key}"
        self._arrays: dict[str, np.ndarray] | None = None

    @property
    def is_complete(self) -> bool:
        return (self.path / _COMPLETE).is_file()

    def build(self, workers: int = 1, progress: bool = True) -> "SegmentationBank":
        """Render the bank unless a complete one with the same key exists."""
        if not self.is_complete:
            check_writable(self.path.parent, "data.cache_dir")
            pixels = self.images * self.image_size**2 * 4
            if pixels > available_memory_bytes() / 2:
                raise MemoryError(
                    f"a segmentation bank of {self.images} images at {self.image_size} px needs "
                    f"{pixels / 2**30:.1f} GiB of memory: use fewer data.train_images or a "
                    "smaller data.image_size"
                )
            build_folder_once(
                self.path, lambda partial: self._render_into(partial, workers, progress)
            )
        return self

    def _render_into(self, partial: Path, workers: int, progress: bool) -> dict:
        renderer = ClutterRenderer(self.objects, self.pool, self.clutter)
        render = functools.partial(_render_images, seed=self.seed, size=self.image_size)
        bar = tqdm(total=self.images, desc="segmentation bank", disable=None if progress else True)
        parts = []
        for part in map_with_renderer(
            render, renderer, index_chunks(self.images), useful_workers(workers, self.images)
        ):
            parts.append(part)
            bar.update(len(part[0]))
        bar.close()
        np.save(partial / "rgb.npy", np.concatenate([part[0] for part in parts]))
        np.save(partial / "labels.npy", np.concatenate([part[1] for part in parts]))
        return {
            "objects": [o.object_id for o in self.objects],
            "pool": [o.object_id for o in self.pool],
            "images": self.images,
            "image_size": self.image_size,
            "clutter": asdict(self.clutter),
        }

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """Memory-mapped ``rgb`` ``(N, h, w, 3)`` and ``labels`` ``(N, h, w)`` (uint8)."""
        if self._arrays is None:
            if not self.is_complete:
                raise RuntimeError(f"segmentation bank {self.path} is not built; call build()")
            self._arrays = {
                name: np.load(self.path / f"{name}.npy", mmap_mode="r")
                for name in ("rgb", "labels")
            }
        return self._arrays


class SegmentationDataset(Dataset):
    """A bank's images as float ``image`` ``(3, h, w)`` in [0, 1] and long ``labels``
    ``(h, w)``, held in memory; with ``appearance``, each image's appearance is drawn afresh at
    each read (``appearance.jitter_appearance``, from a generator seeded by ``seed``)."""

    def __init__(
        self, bank: SegmentationBank, appearance: AppearanceJitter | None = None, seed: int = 0
    ) -> None:
        arrays = bank.arrays
        self.rgb = torch.from_numpy(np.array(arrays["rgb"]))
        self.labels = torch.from_numpy(np.array(arrays["labels"]))
        self.appearance = appearance
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return len(self.rgb)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        image = self.rgb[index].permute(2, 0, 1).float().div_(255)
        if self.appearance is not None:
            image = jitter_appearance(image, self.generator, self.appearance)
        return {"image": image, "labels": self.labels[index].long()}


class SegmentationDataModule(L.LightningDataModule):
    """Cluttered, perturbed tabletop renders with per-pixel labels of ``objects``.

    Args:
        objects: the labelled objects (YCB ids or mesh files), class ``i + 1`` each; the pose
            model they serve must be trained on the same.
        distractors: other objects that stand around them unlabelled; ``None``: every other
            object of the asset root.
        asset_root: folder of the meshes (as ``PairDataModule``'s).
        clutter: how images are drawn (camera, distractors, odds of each perturbation).
        appearance: the training images' appearance drawn afresh at each read (tone curve,
            soft shadows, blur, noise; ``None``: as rendered); validation images stay as
            rendered.
        image_size: the segmenter's input (the renders' longer side reduced to it).
        train_images, val_images: bank sizes (val: another seed, never trained on).
        seed: the data (which images the banks hold and the training order).
        bank_workers: processes that render a bank (each image is seeded alone, so any count
            gives the same bank).
    """

    def __init__(
        self,
        objects: list[str] = DEFAULT_OBJECTS,
        distractors: list[str] | None = None,
        asset_root: str | None = None,
        clutter: ClutterConfig = ClutterConfig(),
        appearance: AppearanceJitter | None = None,
        image_size: int = 128,
        train_images: int = 3000,
        val_images: int = 300,
        batch_size: int = 16,
        num_workers: int = 0,
        bank_workers: int = 2,
        seed: int = 0,
        cache_dir: str = "runs/cache",
    ) -> None:
        super().__init__()
        for key, value in [
            ("train_images", train_images),
            ("val_images", val_images),
            ("batch_size", batch_size),
            ("bank_workers", bank_workers),
        ]:
            if value < 1:
                raise ValueError(f"data.{key}={value!r} must be at least 1")
        if image_size < SIZE_MULTIPLE or image_size % SIZE_MULTIPLE:
            raise ValueError(f"data.image_size={image_size} must be a multiple of {SIZE_MULTIPLE}")
        self.save_hyperparameters()
        self.assets = load_objects(list(objects), asset_root)
        if distractors is None:
            self.pool = other_objects(self.object_ids, asset_root)
        else:
            self.pool = load_objects(list(distractors), asset_root) if distractors else []
        self.clutter, self.appearance = clutter, appearance
        self.image_size = image_size
        self.cache_dir = Path(cache_dir)
        check_writable(self.cache_dir, "data.cache_dir")
        self.counts = {"train": train_images, "val": val_images}
        self._datasets: dict[str, SegmentationDataset] = {}

    @property
    def object_ids(self) -> list[str]:
        return [asset.object_id for asset in self.assets]

    def bank(self, split: str) -> SegmentationBank:
        seed = int(
            np.random.default_rng([self.hparams.seed, 0x5E6, split == "val"]).integers(2**62)
        )
        return SegmentationBank(
            self.assets,
            self.pool,
            self.clutter,
            self.image_size,
            self.counts[split],
            seed,
            self.cache_dir,
        )

    def prepare_data(self) -> None:
        for split in self.counts:
            self.bank(split).build(self.hparams.bank_workers)

    def setup(self, stage: str | None = None) -> None:
        for split in ("train", "val") if stage in (None, "fit") else ("val",):
            if split not in self._datasets:
                appearance = self.appearance if split == "train" else None
                self._datasets[split] = SegmentationDataset(
                    self.bank(split).build(self.hparams.bank_workers),
                    appearance,
                    self.hparams.seed,
                )

    def _loader(self, split: str) -> DataLoader:
        train = split == "train"
        generator = torch.Generator().manual_seed(self.hparams.seed)
        workers = self.hparams.num_workers
        return DataLoader(
            self._datasets[split],
            batch_size=self.hparams.batch_size,
            shuffle=train,
            drop_last=train,
            generator=generator if train else None,
            num_workers=workers,
            multiprocessing_context="spawn" if workers else None,
            pin_memory=torch.cuda.is_available(),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("val")

"""Pair datasets and the LightningDataModule."""

from pathlib import Path
from typing import Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from ..files import check_writable
from ..recipe import DEFAULT_OBJECTS, InputRecipe, PairConfig, RenderConfig
from ..sim.assets import load_objects
from .appearance import AppearanceJitter, jitter_appearance
from .folders import FolderSource, read_views_folder, split_views
from .pairs import prepared_to_pair, views_to_pair
from .sources import OnlineSource, ViewBank

SPLITS = {"train": 0, "val": 1, "test": 2}


class PairDataset(Dataset):
    """Pairs ``(I_src, I_tar, p)``: item ``i`` is a pure function of ``(seed, i)``, so any index,
    in any process, gives the same pair. Indices past ``len`` are valid (fresh pairs), which is
    how ``EpochSampler`` gives each training epoch new pairs.

    With ``precompute_views`` (bank and folder sources) every view is prepared once
    (``ViewBank.prepare``), in the main process when there are workers, which receive the
    prepared tensors in shared memory; a pair is then two look-ups, and the same pair either way.

    ``object_weights`` (``(objects,)``, summing to 1; ``None``: uniform) are the odds of each
    object; ``HardObjectSampling`` sets them during training, and a pair is then a function of
    ``(seed, i)`` and the weights.

    With ``anchor_share`` (bank and folder sources), that share of the pairs take their source
    view among each object's ``anchor_views`` views nearest its view 0 (``anchor_indices``).

    With ``appearance``, each of a pair's two images gets its own appearance change
    (``appearance.jitter_appearance``, drawn from ``(seed, i)`` too), the background kept
    black where the pair masks it."""

    def __init__(
        self,
        source: OnlineSource | ViewBank | FolderSource,
        pair: PairConfig,
        seed: int,
        length: int,
        precompute_views: bool = False,
        anchor_share: float = 0.0,
        anchor_views: int = 32,
        appearance: AppearanceJitter | None = None,
    ) -> None:
        self.source = source
        self.appearance = appearance
        self.anchor_share = anchor_share
        self.anchor_views = anchor_views
        self.object_weights: np.ndarray | None = None
        self.precompute_views = precompute_views
        self._prepared: tuple[tuple, list[dict[str, torch.Tensor]]] | None = None
        self.pair = pair
        self.seed = seed
        self.length = length
        online = isinstance(source, OnlineSource)
        self.num_objects = len(source.renderer.objects if online else source.objects)
        self.render = source.renderer.config if online else source.render_config

    def __len__(self) -> int:
        return self.length

    def __iter__(self):
        """The split's ``len`` pairs (``__getitem__`` alone would iterate forever)."""
        return (self[index] for index in range(self.length))

    def prepared_views(self) -> list[dict[str, torch.Tensor]]:
        """The bank's prepared views for the current centering and masking, made once."""
        key = (self.pair.centering, self.pair.object_size, self.pair.mask_background)
        if self._prepared is None or self._prepared[0] != key:
            self._prepared = (key, self.source.prepare(self.pair))
        return self._prepared[1]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, int(index)])
        sample = self._pair(rng)
        if self.appearance is None:
            return sample
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        for side in ("src", "tar"):
            image = jitter_appearance(sample[f"image_{side}"], generator, self.appearance)
            if self.pair.mask_background:
                image = image * sample[f"mask_{side}"][None]
            sample[f"image_{side}"] = image
        return sample

    def _pair(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        if self.object_weights is None:
            object_index = int(rng.integers(self.num_objects))
        else:
            object_index = int(rng.choice(self.num_objects, p=self.object_weights))
        if not self.precompute_views and isinstance(self.source, OnlineSource):
            view_src, view_tar = self.source.draw_pair(object_index, self.pair, rng)
            sample = views_to_pair(view_src, view_tar, object_index, self.render, self.pair)
            # a pair's views share a fresh light of their own: no other pair is lit by it
            light = int(rng.integers(2**62)) if self.render.shared_lights else -1
            return {**sample, "light": torch.tensor(light)}
        anchored = self.anchor_share > 0 and rng.random() < self.anchor_share
        anchor_views = self.anchor_views if anchored else 0
        src, tar = self.source.draw_pair_indices(object_index, self.pair, rng, anchor_views)
        light = torch.tensor(self.source.light_of(src))
        if not self.precompute_views:
            views = (self.source.view(object_index, index) for index in (src, tar))
            sample = views_to_pair(*views, object_index, self.render, self.pair)
            return {**sample, "light": light}
        views = self.prepared_views()[object_index]
        src_view, tar_view = ({key: value[i] for key, value in views.items()} for i in (src, tar))
        for view in (src_view, tar_view):
            view["image"] = view["image"].float() / 255
        sample = prepared_to_pair(src_view, tar_view, object_index, self.render, self.pair)
        return {**sample, "light": light}


class EpochSampler(Sampler[int]):
    """Indices ``epoch * length + [0, length)`` (shuffled if asked), split across DDP ranks.

    ``set_epoch`` is called by Lightning at each epoch; with ``fresh_each_epoch=False`` the
    same indices repeat (validation and test)."""

    def __init__(self, length: int, fresh_each_epoch: bool, shuffle: bool, seed: int) -> None:
        self.length, self.fresh, self.shuffle, self.seed = length, fresh_each_epoch, shuffle, seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _rank(self) -> tuple[int, int]:
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            return torch.distributed.get_rank(), torch.distributed.get_world_size()
        return 0, 1

    def __iter__(self):
        offset = self.epoch * self.length if self.fresh else 0
        order = np.arange(self.length)
        if self.shuffle:
            order = np.random.default_rng([self.seed, self.epoch]).permutation(self.length)
        rank, world = self._rank()
        return iter((offset + order[rank::world]).tolist())

    def __len__(self) -> int:
        rank, world = self._rank()
        return len(range(rank, self.length, world))


class PairDataModule(L.LightningDataModule):
    """Image pairs of objects rendered by SAPIEN, or of captured views.

    Args:
        objects: YCB object ids (sub-folders of the asset root) or mesh files (metres; any
            format trimesh reads); in ``folder`` mode, views folders (``data/folders.py``).
        asset_root: folder of the meshes; default ``$WBVS_YCB_ROOT`` or ``../shared/assets/ycb``.
        mode: ``online`` renders fresh pairs in the DataLoader workers; ``bank`` renders
            ``views_per_object`` views per object once into ``cache_dir`` and pairs them anew
            every epoch (the paper's regime); ``folder`` reads captured views, one folder per
            object in the ``transforms.json`` convention (nerfstudio / instant-ngp), with their
            own intrinsics: each is warped into the training camera of ``render`` (its
            ``fov_deg`` and size; choose a field of view that holds your views' objects).
            A folder's views are split by ``seed``: ``eval_views_per_object`` to val, as many
            to test, the rest to train; they are always prepared once in memory.
        render: how views are rendered (image size, camera ranges, occluders, light).
        pair: centering, background masking and the range of relative rotation.
        train_pairs, val_pairs, test_pairs: pairs per epoch in each split.
        views_per_object, eval_views_per_object: bank sizes for train and for val/test.
        seed: the dataset: which views the banks hold and which pairs are drawn (train, val
            and test use disjoint streams derived from it, the train order too). It is not
            ``seed_everything``, which seeds the network's initialisation: a sweep
            over ``seed_everything`` trains every seed on the same data and validates on the
            same pairs, so seeds differ by their initialisation alone; sweep ``data.seed`` too to
            vary the data.
        num_workers: DataLoader worker processes, started with ``spawn`` (SAPIEN cannot survive
            a fork after rendering).
        bank_workers: processes that render a bank (each view is seeded alone, so any count
            gives the same bank bit for bit).
        anchor_share: the share of training pairs (bank and folder modes) whose source view is
            one of each object's ``anchor_views`` views nearest its first view, the rest drawn
            as usual; validation and test pairs never are. Beyond the paper: where the batch's
            views of an object are spread evenly about a near-symmetry (a can's turn about its
            axis), ``L_equi``'s pull on each feature averages out over its partners; partners
            gathered about one view keep it pointing at that view's turn.
        anchor_views: how many views form an object's anchor set (>= 1).
        appearance: the training pairs' images get an appearance change each, drawn afresh
            for every pair (tone curve, exposure, soft shadow, blur, noise:
            ``appearance.AppearanceJitter``), for cameras unlike the renderer; validation and
            test pairs stay as rendered.
        precompute_views: in ``bank`` mode, centre and resize every bank view once per process
            and keep them in memory (uint8, ``4 * image_size**2`` bytes a view; refused beyond
            half the available memory), so that a pair costs two look-ups instead of two warps
            (its images at most 0.5/255 from the warped ones). With workers they are made once,
            in the main process, and shared with the workers, not copied into each.
    """

    def __init__(
        self,
        objects: list[str] = DEFAULT_OBJECTS,
        asset_root: str | None = None,
        mode: Literal["online", "bank", "folder"] = "online",
        render: RenderConfig = RenderConfig(),
        pair: PairConfig = PairConfig(),
        train_pairs: int = 2048,
        val_pairs: int = 256,
        test_pairs: int = 256,
        views_per_object: int = 1000,
        eval_views_per_object: int = 100,
        batch_size: int = 32,
        num_workers: int = 0,
        bank_workers: int = 2,
        seed: int = 0,
        cache_dir: str = "runs/cache",
        precompute_views: bool = False,
        anchor_share: float = 0.0,
        anchor_views: int = 32,
        appearance: AppearanceJitter | None = None,
    ) -> None:
        super().__init__()
        if mode not in ("online", "bank", "folder"):
            raise ValueError(f"data.mode={mode!r} must be 'online', 'bank' or 'folder'")
        for key, value in [
            ("train_pairs", train_pairs),
            ("val_pairs", val_pairs),
            ("test_pairs", test_pairs),
            ("batch_size", batch_size),
            ("bank_workers", bank_workers),
            ("anchor_views", anchor_views),
        ]:
            if value < 1:
                raise ValueError(f"data.{key}={value!r} must be at least 1")
        if precompute_views and mode == "online":
            raise ValueError(
                "data.precompute_views=true needs data.mode=bank; set data.precompute_views=false"
                " to render online"
            )
        if num_workers < 0:
            raise ValueError(f"data.num_workers={num_workers!r} must be >= 0")
        if not 0.0 <= anchor_share <= 1.0:
            raise ValueError(f"data.anchor_share={anchor_share!r} must be a share in [0, 1]")
        if anchor_share and mode == "online":
            raise ValueError(
                "data.anchor_share draws sources among a fixed set of views: it needs "
                "data.mode=bank or folder (or set data.anchor_share=0)"
            )
        self.save_hyperparameters()
        self.folders = [read_views_folder(folder) for folder in objects] if mode == "folder" else []
        self.assets = [] if mode == "folder" else load_objects(list(objects), asset_root)
        if len(set(self.object_ids)) < len(self.object_ids):
            raise ValueError(f"data.objects names one object twice: {self.object_ids}")
        self.render = render
        self.pair = pair
        self.appearance = appearance
        self.mode = mode
        self.seed = seed
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.cache_dir = Path(cache_dir)
        self.lengths = {"train": train_pairs, "val": val_pairs, "test": test_pairs}
        if mode == "bank":
            check_writable(self.cache_dir, "data.cache_dir")
        self._datasets: dict[str, PairDataset] = {}

    @property
    def image_size(self) -> int:
        return self.render.image_size

    @property
    def recipe(self) -> InputRecipe:
        return InputRecipe.of(self.render, self.pair)

    @property
    def object_ids(self) -> list[str]:
        if self.folders:
            return [folder.name for folder in self.folders]
        return [asset.object_id for asset in self.assets]

    def split_seed(self, split: str) -> int:
        return int(np.random.default_rng([self.seed, SPLITS[split]]).integers(2**62))

    def source(self, split: str) -> OnlineSource | ViewBank | FolderSource:
        """Where the split's views come from (a bank is not built here: ``build`` it)."""
        if self.mode == "online":
            return OnlineSource(self.assets, self.render)
        if self.mode == "folder":
            eval_views, seed = self.hparams.eval_views_per_object, self.split_seed("train")
            views = [split_views(folder, eval_views, seed)[split] for folder in self.folders]
            return FolderSource(views, self.render)
        count = (
            self.hparams.views_per_object
            if split == "train"
            else self.hparams.eval_views_per_object
        )
        return ViewBank(self.assets, self.render, count, self.split_seed(split), self.cache_dir)

    @staticmethod
    def _splits_for(stage: str | None) -> list[str]:
        wanted = {
            "fit": ["train", "val"],
            "validate": ["val"],
            "test": ["test"],
            "predict": ["test"],
        }
        return wanted.get(stage, list(SPLITS))

    def prepare_data(self) -> None:
        """Render the banks the current trainer stage needs (once, on the main process)."""
        if self.mode == "bank":
            trainer = getattr(self, "trainer", None)
            stage = trainer.state.fn.value if trainer is not None and trainer.state.fn else None
            for split in self._splits_for(stage):
                self.source(split).build(self.hparams.bank_workers)

    def dataset(self, split: str) -> PairDataset:
        if split not in self._datasets:
            source = self.source(split)
            if isinstance(source, ViewBank):
                source.build(self.hparams.bank_workers)
            self._datasets[split] = PairDataset(
                source,
                self.pair,
                self.split_seed(split),
                self.lengths[split],
                self.hparams.precompute_views or self.mode == "folder",
                anchor_share=self.hparams.anchor_share if split == "train" else 0.0,
                anchor_views=self.hparams.anchor_views,
                appearance=self.appearance if split == "train" else None,
            )
        return self._datasets[split]

    def setup(self, stage: str | None = None) -> None:
        for split in self._splits_for(stage):
            self.dataset(split)

    def dataloader(self, split: str) -> DataLoader:
        dataset = self.dataset(split)
        train = split == "train"
        sampler = EpochSampler(
            len(dataset),
            fresh_each_epoch=train,
            shuffle=train,
            seed=dataset.seed,
        )
        workers = self.num_workers
        if workers and dataset.precompute_views:
            # made once here: spawned workers get them in shared memory (torch's pickling of
            # tensors for DataLoader workers), not a copy each, at every epoch
            dataset.prepared_views()
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=sampler,
            num_workers=workers,
            multiprocessing_context="spawn" if workers else None,
            persistent_workers=False,
            drop_last=train,
            pin_memory=torch.cuda.is_available(),
        )

    def train_dataloader(self) -> DataLoader:
        return self.dataloader("train")

    def val_dataloader(self) -> DataLoader:
        return self.dataloader("val")

    def test_dataloader(self) -> DataLoader:
        return self.dataloader("test")

    def predict_dataloader(self) -> DataLoader:
        return self.dataloader("test")

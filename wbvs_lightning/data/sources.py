"""Where views come from: rendered on demand (``online``) or from a cached bank (``bank``)."""

import functools
import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..files import check_writable, exclusive_lock
from ..recipe import PairConfig, RenderConfig, View
from ..sim.assets import ObjectAsset
from ..sim.scene import Light, ObjectRenderer
from ..views import prepare_views
from .pairs import camera_angles, draw_pair_indices, pick_in_range
from .workers import index_chunks, map_with_renderer, useful_workers

BANK_FORMAT_VERSION = 2  # 2: each view seeded alone (1: one stream for the whole bank)
_COMPLETE = "complete.json"


class OnlineSource:
    """Renders fresh views for every pair. The renderer builds its SAPIEN scene lazily, in the
    process that first renders (a DataLoader worker)."""

    def __init__(self, objects: list[ObjectAsset], render: RenderConfig) -> None:
        self.renderer = ObjectRenderer(objects, render)

    def draw_pair(
        self, object_index: int, config: PairConfig, rng: np.random.Generator, candidates: int = 256
    ) -> tuple[View, View]:
        """A source view and a target view whose camera rotation lies in the pair's range.

        The target pose is chosen before anything is rendered, among ``candidates`` poses: half
        from the hemisphere, half turned about the object by an angle in the range (so narrow
        ranges are reachable too).
        """
        renderer = self.renderer
        light = renderer.draw_light(rng) if renderer.config.shared_lights else None
        source = renderer.sample_view(object_index, rng, light=light)
        angle_range = (config.min_angle_deg, config.max_angle_deg)
        for _ in range(20):
            poses = np.concatenate(
                [
                    renderer.sample_pose(object_index, rng, candidates // 2),
                    renderer.sample_pose_near(
                        object_index, source.T_world_cam, angle_range, rng, candidates // 2
                    ),
                ]
            )
            pose = poses[pick_in_range(camera_angles(source.T_world_cam, poses), config, rng)]
            target = renderer.render(object_index, pose, rng, light)
            if renderer.accepts(target):
                return source, target
        return source, renderer.sample_view(object_index, rng, light=light)


def bank_key(
    objects: list[ObjectAsset], render: RenderConfig, views_per_object: int, seed: int
) -> str:
    """Hash of everything that determines a bank's images."""
    content = {
        "version": BANK_FORMAT_VERSION,
        "objects": [(o.object_id, o.digest) for o in objects],
        "render": render.to_dict(),
        "views_per_object": views_per_object,
        "seed": seed,
    }
    return hashlib.sha1(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


BYTES_PER_PREPARED_PIXEL = 4  # uint8 RGB and a bool mask
BYTES_PER_RENDERED_PIXEL = 8  # a render: uint8 RGB, a bool mask, float32 depth
BYTES_PER_BANK_PIXEL = 6  # a bank's files: uint8 RGB, bool mask, float16 depth


def available_memory_bytes() -> int:
    """``MemAvailable`` of ``/proc/meminfo`` (what can be allocated without swapping), else the
    free physical pages."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def check_memory(views: int, image_size: int) -> None:
    """Refuse to prepare ``views`` views in memory when they would take over half of what is
    available now."""
    needed = views * (BYTES_PER_PREPARED_PIXEL * image_size**2 + 256)
    available = available_memory_bytes()
    if needed > available / 2:
        raise MemoryError(
            f"data.precompute_views needs about {needed / 2**30:.2f} GiB per process for {views}"
            f" views at {image_size} px, over half of the {available / 2**30:.1f} GiB available;"
            " set data.precompute_views=false, or use fewer views or smaller images"
        )


def prepare_compact(
    rgb: np.ndarray,
    mask: np.ndarray,
    T_world_cam: np.ndarray,
    render: RenderConfig,
    config: PairConfig,
    K: np.ndarray | None = None,
    chunk: int = 256,
) -> dict[str, torch.Tensor]:
    """``prepare_views`` of ``N`` views, ``chunk`` at a time, with the images stored as uint8
    (``image`` ``(N, 3, h, w)``; ``PairDataset`` turns a pair's back into float in [0, 1], at
    most 0.5/255 off): 4 bytes a pixel instead of 13."""
    parts = []
    for start in range(0, len(rgb), chunk):
        part = prepare_views(
            rgb[start : start + chunk],
            mask[start : start + chunk],
            T_world_cam[start : start + chunk],
            render,
            config,
            None if K is None else K[start : start + chunk],
        )
        part["image"] = (part["image"] * 255).round_().to(torch.uint8)
        parts.append(part)
    return {key: torch.cat([part[key] for part in parts]) for key in parts[0]}


def build_folder_once(path: Path, write: Callable[[Path], dict]) -> None:
    """Make the cached folder ``path`` unless it is complete: ``write(partial)`` fills a
    temporary folder beside it and returns what its ``complete.json`` records; the folder is
    renamed into place with that file last, so an interrupted build is never mistaken for a
    complete one. Builders of one folder take turns on ``<path>.lock`` (an advisory ``flock``,
    released by the kernel when its holder dies, even by ``kill -9``; the file names the
    holder's pid): the second process waits and then finds the folder the first one built."""

    def announce(holder: str) -> None:
        print(f"waiting for process {holder}, which is building {path}", flush=True)

    lock = path.parent / f"{path.name}.lock"
    with exclusive_lock(lock, str(path), on_wait=announce):
        if (path / _COMPLETE).is_file():  # the process we waited for built it
            return
        # under the lock, a partial folder is a dead builder's
        for stale in path.parent.glob(f"{path.name}.partial-*"):
            shutil.rmtree(stale, ignore_errors=True)
        partial = path.parent / f"{path.name}.partial-{os.getpid()}"
        partial.mkdir()
        try:
            info = write(partial)
            (partial / _COMPLETE).write_text(json.dumps(info, indent=1))
            if path.exists():  # left by a builder killed between its rename and now
                shutil.rmtree(path)
            partial.rename(path)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise


def view_rng(seed: int, object_index: int, view_index: int) -> np.random.Generator:
    """A bank view's random stream: each view is a function of ``(seed, object, index)`` alone."""
    return np.random.default_rng([seed, object_index, view_index, 0xBA7C])


def _render_views(
    renderer: ObjectRenderer, task: tuple[int, range, list[Light | None]], seed: int
) -> dict[str, np.ndarray]:
    """Bank views ``indices`` of one object, view ``i`` under ``lights[i % len(lights)]``, as the
    bank's arrays: ``rgb``, ``mask``, ``depth`` (float16) and ``T_world_cam``."""
    object_index, indices, lights = task
    views = [
        renderer.sample_view(
            object_index, view_rng(seed, object_index, i), light=lights[i % len(lights)]
        )
        for i in indices
    ]
    return {
        "rgb": np.stack([v.rgb for v in views]),
        "mask": np.stack([v.mask for v in views]),
        "depth": np.stack([v.depth for v in views]).astype(np.float16),
        "T_world_cam": np.stack([v.T_world_cam for v in views]),
    }


class ViewBank:
    """``views_per_object`` views of each object, rendered once into ``cache_dir`` and reused
    while their key (render config, objects and their mesh contents, count, seed) matches.

    A bank is built once (``build_folder_once``: a temporary folder renamed into place, builders
    taking turns on ``bank-<key>.lock``); a second process waits and then reuses it.
    """

    def __init__(
        self,
        objects: list[ObjectAsset],
        render: RenderConfig,
        views_per_object: int,
        seed: int,
        cache_dir: str | os.PathLike,
    ) -> None:
        if views_per_object < 2 * max(render.shared_lights, 1):
            raise ValueError(
                f"views_per_object={views_per_object!r} must be at least 2 per light "
                f"(render.lights={render.lights})"
            )
        self.objects = objects
        self.render_config = render
        self.views_per_object = views_per_object
        self.seed = seed
        self.key = bank_key(objects, render, views_per_object, seed)
        self.path = Path(cache_dir).expanduser() / f"bank-{self.key}"
        self._arrays: list[dict[str, np.ndarray]] | None = None

    @property
    def is_complete(self) -> bool:
        return (self.path / _COMPLETE).is_file()

    def build(self, workers: int = 1, progress: bool = True) -> "ViewBank":
        """Render the bank unless a complete one with the same key exists, in ``workers``
        processes (any count renders the same bank: each view is seeded alone)."""
        if not self.is_complete:
            check_writable(self.path.parent, "data.cache_dir")
            self.check_size()
            build_folder_once(
                self.path, lambda partial: self._render_into(partial, workers, progress)
            )
        return self

    def check_size(self) -> None:
        """Refuse, before rendering, a bank whose one object's views would take over half the
        memory available, or whose files would not fit on the cache's disk."""
        pixels = self.render_config.render_size**2
        in_memory = self.views_per_object * pixels * BYTES_PER_RENDERED_PIXEL
        on_disk = len(self.objects) * self.views_per_object * pixels * BYTES_PER_BANK_PIXEL
        available, free = available_memory_bytes(), shutil.disk_usage(self.path.parent).free
        if in_memory > available / 2 or on_disk > free:
            raise MemoryError(
                f"a bank of {self.views_per_object} views per object at "
                f"{self.render_config.render_size} px needs {in_memory / 2**30:.1f} GiB of memory "
                f"per object and {on_disk / 2**30:.1f} GiB in data.cache_dir (available: "
                f"{available / 2**30:.1f} GiB, {free / 2**30:.1f} GiB free there); use fewer "
                "views (data.views_per_object) or smaller images (data.render.image_size)"
            )

    def _render_into(self, partial: Path, workers: int, progress: bool) -> dict:
        renderer = ObjectRenderer(self.objects, self.render_config)
        lights = [self._shared_lights(renderer, index) for index in range(len(self.objects))]
        tasks = [
            (object_index, indices, lights[object_index])
            for object_index in range(len(self.objects))
            for indices in index_chunks(self.views_per_object)
        ]
        render = functools.partial(_render_views, seed=self.seed)
        total = len(self.objects) * self.views_per_object
        bar = tqdm(total=total, desc="bank", disable=None if progress else True)
        parts: list[dict[str, np.ndarray]] = []
        for (object_index, indices, _), part in zip(
            tasks,
            map_with_renderer(render, renderer, tasks, useful_workers(workers, total)),
            strict=True,
        ):
            parts.append(part)
            bar.update(len(indices))
            if indices.stop == self.views_per_object:  # the object's last views
                folder = partial / self.objects[object_index].object_id
                folder.mkdir()
                for name in parts[0]:
                    np.save(folder / f"{name}.npy", np.concatenate([p[name] for p in parts]))
                parts = []
        bar.close()
        return {
            "key": self.key,
            "objects": [o.object_id for o in self.objects],
            "views_per_object": self.views_per_object,
            "render": self.render_config.to_dict(),
        }

    def _shared_lights(self, renderer: ObjectRenderer, object_index: int) -> list[Light | None]:
        """The object's ``render.lights`` shared lights (``[None]``: each view its own)."""
        rng = np.random.default_rng([self.seed, object_index, 0x1167])
        return [renderer.draw_light(rng) for _ in range(self.render_config.shared_lights)] or [None]

    @property
    def arrays(self) -> list[dict[str, np.ndarray]]:
        """Per object, memory-mapped ``rgb``, ``mask``, ``depth`` and ``T_world_cam`` arrays."""
        if self._arrays is None:
            if not self.is_complete:
                raise RuntimeError(f"view bank {self.path} is not built; call build() first")
            self._arrays = [
                {
                    name: np.load(self.path / asset.object_id / f"{name}.npy", mmap_mode="r")
                    for name in ("rgb", "mask", "depth", "T_world_cam")
                }
                for asset in self.objects
            ]
        return self._arrays

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_arrays": None}

    def view(self, object_index: int, view_index: int) -> View:
        arrays = self.arrays[object_index]
        return View(
            rgb=np.array(arrays["rgb"][view_index]),
            mask=np.array(arrays["mask"][view_index]),
            depth=np.array(arrays["depth"][view_index], dtype=np.float32),
            T_world_cam=np.array(arrays["T_world_cam"][view_index]),
        )

    def prepare(self, config: PairConfig) -> list[dict[str, torch.Tensor]]:
        """Per object, every bank view through ``prepare_views``, kept compact
        (``prepare_compact``)."""
        check_memory(len(self.objects) * self.views_per_object, self.render_config.image_size)
        return [
            prepare_compact(
                arrays["rgb"], arrays["mask"], arrays["T_world_cam"], self.render_config, config
            )
            for arrays in self.arrays
        ]

    def draw_pair_indices(
        self,
        object_index: int,
        config: PairConfig,
        rng: np.random.Generator,
        anchor_views: int = 0,
    ) -> tuple[int, int]:
        """Indices of two distinct bank views of the object with a camera rotation in the
        pair's range, under one light when ``render.lights`` is set; the source among the
        ``anchor_views`` anchors if given (``draw_pair_indices``)."""
        poses = self.arrays[object_index]["T_world_cam"]
        lights = self.render_config.shared_lights
        return draw_pair_indices(poses, config, rng, lights, anchor_views)

    def light_of(self, view_index: int) -> int:
        """Which of the object's ``render.lights`` lit the view (-1: a light of its own)."""
        lights = self.render_config.shared_lights
        return view_index % lights if lights else -1

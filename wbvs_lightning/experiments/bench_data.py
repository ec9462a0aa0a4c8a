"""Data throughput: rendered pairs per second, online and from a bank (a benchmark, not a test)."""

import hashlib
import tempfile
import time
from pathlib import Path

from torch.utils.data import DataLoader

from ..data.datamodule import PairDataModule
from ..recipe import PairConfig, RenderConfig
from .lightning import lightning_cli


def measure_pairs_per_second(dm: PairDataModule, pairs: int, num_workers: int) -> float:
    """Pairs per second through a DataLoader over the train split, after a warm-up batch."""
    dataset = dm.dataset("train")
    loader = DataLoader(
        dataset,
        batch_size=8,
        num_workers=num_workers,
        multiprocessing_context="spawn" if num_workers else None,
        sampler=range(pairs + 8 * max(1, num_workers)),
    )
    iterator = iter(loader)
    for _ in range(max(1, num_workers)):  # warm-up: each worker builds its scene once
        next(iterator)
    start, count = time.perf_counter(), 0
    for batch in iterator:
        count += len(batch["pose"])
    return count / (time.perf_counter() - start)


def run(
    sizes: list[int],
    objects: list[str],
    pairs: int,
    workers: list[int],
    views_per_object: int,
    centering: bool = True,
) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for size in sizes:
            for mode in ("online", "bank"):
                dm = PairDataModule(
                    objects=objects,
                    mode=mode,
                    render=RenderConfig(image_size=size),
                    pair=PairConfig(centering=centering),
                    train_pairs=pairs,
                    views_per_object=views_per_object,
                    cache_dir=cache,
                )
                build_rate = None
                if mode == "bank":
                    start = time.perf_counter()
                    dm.dataset("train")
                    build_rate = views_per_object * len(objects) / (time.perf_counter() - start)
                for num_workers in workers:
                    rate = measure_pairs_per_second(dm, pairs, num_workers)
                    row = {
                        "size": size,
                        "mode": mode,
                        "workers": num_workers,
                        "pairs_per_s": rate,
                        "bank_views_per_s": build_rate,
                    }
                    rows.append(row)
                    bank = f"  (bank build: {build_rate:.1f} views/s)" if build_rate else ""
                    print(
                        f"{size:>4} px  {mode:<6}  workers={num_workers}  "
                        f"{rate:7.1f} pairs/s{bank}",
                        flush=True,
                    )
    return rows


def folder_digest(folder: Path) -> str:
    """sha256 of every ``.npy`` file under ``folder``, in the order of their paths."""
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*.npy")):
        digest.update(str(path.relative_to(folder)).encode())
        with open(path, "rb") as file:
            while block := file.read(1 << 24):
                digest.update(block)
    return digest.hexdigest()


def time_bank_builds(fit_args: list[str], workers: list[int]) -> list[dict]:
    """Build the train and val banks of the fit ``fit_args`` into a fresh temporary cache once
    per worker count; each row holds the seconds and views of each split and its files' digest
    (equal digests: the counts built the same banks)."""
    rows = []
    for count in workers:
        with tempfile.TemporaryDirectory() as cache:
            arguments = [*fit_args, f"--data.cache_dir={cache}", f"--data.bank_workers={count}"]
            data = lightning_cli(arguments, run=False).datamodule
            if data.mode != "bank":
                raise ValueError(f"bench-bank needs data.mode=bank (this fit's is {data.mode!r})")
            row: dict = {"workers": count}
            for split in ("train", "val"):
                bank = data.source(split)
                start = time.perf_counter()
                bank.build(count, progress=False)
                row[f"{split}_s"] = time.perf_counter() - start
                row[f"{split}_views"] = len(bank.objects) * bank.views_per_object
                row[f"{split}_digest"] = folder_digest(bank.path)[:16]
            print(
                f"workers={count}  train {row['train_s']:.1f} s ({row['train_views']} views)  "
                f"val {row['val_s']:.1f} s ({row['val_views']} views)  "
                f"digests {row['train_digest']} {row['val_digest']}",
                flush=True,
            )
            rows.append(row)
    return rows

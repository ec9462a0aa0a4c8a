"""The benchmark tools (``bench-*``, ``compare-worlds``), one function each, as in ``tools``:
each prints the figures of what it measures; the measuring lives with the benchmark."""

import json
from pathlib import Path

import pandas as pd
import torch

from ..data.datamodule import DEFAULT_OBJECTS
from ..files import check_writable
from ..masks import SUPPORT_TOLERANCE_M, MaskPredictor
from ..servo.api import ServoConfig
from ..sim.clutter import ClutterConfig
from ..sim.mitsuba_scene import PathTracing
from . import bench_data as data_benchmark
from . import bench_elevation as elevation_benchmark
from . import bench_estimate as estimate_benchmark
from . import bench_free_camera as free_camera_benchmark
from . import bench_segment as segment_benchmark
from . import compare_worlds as worlds_comparison
from .bench_train import compare_variants, measure_fit
from .reports import markdown_table


def bench_data(
    sizes: list[int] = [224, 128],  # noqa: B006 (never mutated; the signature is the CLI)
    objects: list[str] = ["003_cracker_box", "006_mustard_bottle"],  # noqa: B006
    pairs: int = 64,
    workers: list[int] = [0, 2],  # noqa: B006
    views_per_object: int = 64,
) -> None:
    """Print rendered pairs per second, online and from a bank.

    Args:
        sizes: image sizes (px) measured.
        objects: YCB ids rendered.
        pairs: pairs drawn per measurement.
        workers: DataLoader worker counts measured.
        views_per_object: size of the measured bank.
    """
    data_benchmark.run(sizes, objects, pairs, workers, views_per_object)


def bench_bank(
    fit_args: list[str] = [],  # noqa: B006
    workers: list[int] = [1, 2],  # noqa: B006
) -> None:
    """Print how long a fit's train and val banks take to build in a fresh temporary cache,
    with each count of ``data.bank_workers``, and their files' digests (the same for every
    count: each view is seeded alone).

    Args:
        fit_args: the fit's LightningCLI arguments, given after ``--``
            (``bench-bank --workers 1 2 -- -c sweeps/centering.yaml``).
        workers: the worker counts measured, in turn.
    """
    if not fit_args:
        raise ValueError(
            "bench-bank needs the fit's arguments after -- (e.g. -- -c sweeps/centering.yaml)"
        )
    if min(workers, default=0) < 1:
        raise ValueError(f"--workers {workers} must name counts of at least 1")
    rows = data_benchmark.time_bank_builds(fit_args, workers)
    if len({(row["train_digest"], row["val_digest"]) for row in rows}) > 1:
        raise RuntimeError("the worker counts built different banks: report this as a bug")


def bench_train(
    fit_args: list[str] = [],  # noqa: B006
    steps: int = 20,
    variants: Path | None = None,
    threads: int | None = None,
    interop_threads: int | None = None,
    json_out: Path | None = None,
) -> None:
    """Print training pairs per second: data only, model only, end to end.

    Args:
        fit_args: the fit's LightningCLI arguments, given after ``--``
            (``bench-train --steps 20 -- -c sweeps/centering.yaml --data.batch_size=64``).
        steps: optimiser steps measured.
        variants: YAML of ``label: {overrides: [...], threads: N, interop_threads: N}``; each
            is measured in its own process and one table compares them.
        threads: ``torch.set_num_threads``.
        interop_threads: ``torch.set_num_interop_threads``.
        json_out: also write the rates here.
    """
    if not fit_args:
        raise ValueError(
            "bench-train needs the fit's arguments after -- (e.g. -- -c sweeps/centering.yaml)"
        )
    if variants is not None:
        print(compare_variants(variants, fit_args, steps))
        return
    rates = measure_fit(fit_args, steps, threads, interop_threads)
    print(
        f"device={rates['device']} image_size={rates['image_size']} batch={rates['batch']} "
        f"threads={rates['threads']}/{rates['interop_threads']}"
    )
    for key in ("data_only", "model_only", "end_to_end"):
        print(f"  {key:<11} {rates[key]:8.1f} pairs/s  {2 * rates[key]:8.1f} img/s")
    if json_out is not None:
        json_out.write_text(json.dumps(rates))


def bench_segment(
    *,
    segmenter: str,
    images: int = 120,
    seed: int = 1000,
    clutter: ClutterConfig = ClutterConfig(),
    asset_root: str | None = None,
    out: Path | None = None,
    episodes: str | None = None,
    world: str = "sapien",
    mitsuba: PathTracing = PathTracing(),
    support_tolerance_m: float | None = SUPPORT_TOLERANCE_M,
) -> None:
    """Print a segmenter's IoU per object and time per mask as the servo loop uses it.

    Args:
        segmenter: checkpoint of fit -c sweeps/segment.yaml.
        images: fresh cluttered renders (image i shows object i mod objects).
        seed: their stream (the banks' seeds are drawn from data.seed: another stream).
        clutter: how they are drawn (default: the servo camera's 384 px, the banks' odds).
        asset_root: folder of the YCB meshes.
        out: also write the figures there as JSON.
        episodes: instead of cluttered renders, every episode's target and start image of
            this episodes file (or packaged name), rendered in --world.
        world: the renderer of --episodes' images: sapien or mitsuba (as servo --world).
        mitsuba: how the mitsuba world renders.
        support_tolerance_m: --episodes' masks drop what lies this near the support surface
            or beyond it, as the loop's (null: keep it).
    """
    if images < 1:
        raise ValueError(f"--images={images} must be at least 1")
    if episodes is None and world != "sapien":
        raise ValueError(f"--world={world} renders an episodes file's images: give --episodes")
    predictor = MaskPredictor.load(segmenter, support_tolerance_m)
    if episodes is None:
        figures = segment_benchmark.measure(predictor, images, seed, clutter, asset_root)
    else:
        figures = segment_benchmark.measure_episodes(
            predictor, episodes, world, mitsuba, asset_root
        )
    formats = {"IoU": "{:.3f}", "found nowhere": "{:.2f}", "IoU, image alone": "{:.3f}"}
    print(markdown_table(segment_benchmark.per_object(figures), formats, index=False))
    print(
        f"{figures['images']} images at {figures['image_size']} px: {figures['ms_per_mask']:.1f} "
        f"ms per mask (median; mean {figures['ms_per_mask_mean']:.1f}), "
        f"{torch.get_num_threads()} threads"
    )
    if out is not None:
        check_writable(out.parent, "--out")
        out.write_text(json.dumps(figures, indent=1))
        print(f"wrote {out}")


def bench_estimate(
    *,
    ckpt: str,
    episodes: tuple[str, ...] = ("ycb6.json",),
    rolls: tuple[int, ...] = (1, 8),
    asset_root: str | None = None,
    out: Path | None = None,
    world: str = "sapien",
    mitsuba: PathTracing = PathTracing(),
    reduced_looks: bool = True,
) -> None:
    """Print the learned stage's one-shot estimate error (its first coarse step in every
    episode) per object, for each number of rolled copies.

    Args:
        ckpt: checkpoint of an ours fit run.
        episodes: episodes JSONs (or packaged names).
        rolls: the rolled copies of the current view to average over (1: one estimate).
        asset_root: folder of the YCB meshes.
        out: also write every episode's errors there as CSV.
        world: the renderer of the episodes' images (sapien or mitsuba, as servo --world).
        mitsuba: how the mitsuba world renders.
        reduced_looks: the start image at the model's training render size, as the servo's
            ``--loop.reduced_looks`` takes it (``--no_reduced_looks``: at the camera's size).
    """
    if not rolls or min(rolls) < 1:
        raise ValueError(f"--rolls={rolls} must list numbers of copies, each at least 1")
    errors = estimate_benchmark.first_step_errors(
        ckpt, list(episodes), list(rolls), asset_root, world, mitsuba, reduced_looks
    )
    formats = {"median deg": "{:.1f}", "< 10 deg": "{:.2f}", "< 20 deg": "{:.2f}"}
    print(markdown_table(estimate_benchmark.summary(errors), formats, index=False))
    save_table(errors, out)


def bench_free_camera(
    *,
    ckpt: str,
    segmenter: str | None = None,
    episodes: str = "ycb6.json",
    per_object: int | None = None,
    max_steps: int = 30,
    servo: ServoConfig = ServoConfig(),
    mitsuba: PathTracing = PathTracing(),
    asset_root: str | None = None,
    out: Path | None = None,
) -> None:
    """Print how the servo API (``load_servo``, ours+vs) does with Mitsuba's free-flying camera
    from each episode's start pose to its target image, no arm in the loop: strict success, the
    share and the false ``converged`` ends (over 5 deg / 2 cm off), errors, steps, time a look.

    Args:
        ckpt: checkpoint of an ours fit run.
        segmenter: a segmenter checkpoint: its masks (target included) instead of Mitsuba's.
        episodes: episodes JSON (or a packaged name).
        per_object: only the first this many episodes of each object (Mitsuba is slow).
        max_steps: the most moves an episode.
        servo: the servo's settings (gains, bounds, the image check).
        mitsuba: how the mitsuba world renders.
        asset_root: folder of the YCB meshes.
        out: also write every episode's row there as CSV.
    """
    results = free_camera_benchmark.free_camera_results(
        ckpt, segmenter, episodes, per_object, max_steps, servo, mitsuba, asset_root
    )
    table = free_camera_benchmark.summary(results)
    formats = {"strict": "{:.3f}", "converged": "{:.3f}", "median deg": "{:.2f}"}
    formats |= {column: "{:.1f}" for column in ("steps", "render ms", "segment ms", "estimate ms")}
    print(markdown_table(table, formats, index=False))
    save_table(results, out)


def bench_elevation(
    *,
    ckpt: str,
    objects: list[str] = DEFAULT_OBJECTS,
    bands_deg: tuple[tuple[float, float], ...] = elevation_benchmark.BANDS_DEG,
    pairs: int = 30,
    image_size: int = 384,
    seed: int = 0,
    asset_root: str | None = None,
    out: Path | None = None,
) -> None:
    """Print the learned stage's median one-shot rotation error per object and camera
    elevation band (pairs of the object alone, 15-35 deg apart in azimuth, any roll).

    Args:
        ckpt: checkpoint of an ours fit run.
        objects: YCB ids or mesh files.
        bands_deg: elevation bands (low, high), degrees above the table; both cameras of a
            pair lie in one band.
        pairs: pairs per object and band.
        image_size: px of the renders (the servo camera's field of view, 45 deg).
        seed: the pairs' seed.
        asset_root: folder of the YCB meshes.
        out: also write every pair's error there as CSV.
    """
    errors = elevation_benchmark.elevation_errors(
        ckpt, objects, tuple(tuple(band) for band in bands_deg), pairs, image_size, seed, asset_root
    )
    table = elevation_benchmark.median_table(errors)
    print(markdown_table(table, {band: "{:.1f}" for band in table.columns}))
    save_table(errors, out)


def save_table(frame: pd.DataFrame, out: Path | None) -> None:
    """Write ``frame`` as CSV to ``out`` (``--out``), if one was given."""
    if out is not None:
        check_writable(out.parent, "--out")
        frame.to_csv(out, index=False)
        print(f"wrote {out}")


def compare_worlds(
    *,
    episodes: str = "ycb6_perturbed.json",
    ids: list[int] = [0, 9, 17],  # noqa: B006
    out: Path | None = None,
    mitsuba: PathTracing = PathTracing(),
    asset_root: str | None = None,
) -> None:
    """Render episodes' target and start images in SAPIEN and in Mitsuba side by side; print how
    far their masks and depth agree and each world's time a frame.

    Args:
        episodes: episodes JSON (or a packaged name).
        ids: the episodes shown, one row of the figure each.
        out: the figure (PNG: SAPIEN target, Mitsuba target, SAPIEN start, Mitsuba start).
        mitsuba: how the mitsuba world renders.
        asset_root: folder of the YCB meshes.
    """
    rows = worlds_comparison.compare_worlds(episodes, ids, out, mitsuba, asset_root)
    formats = {"mask_iou": "{:.3f}", "depth_diff_m": "{:.4f}", "pose_diff": "{:.1e}"}
    formats |= {column: "{:.2f}" for column in rows.columns if column.endswith("_s")}
    print(markdown_table(rows, formats, index=False))
    if out is not None:
        print(f"wrote {out}")

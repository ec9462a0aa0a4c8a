"""The project's tools, one function each: ``python -m wbvs_lightning <tool>`` (``cli.TOOLS``)
builds its options from the function's signature and docstring (jsonargparse), so every default
is set here once, and every tool takes ``--config <yaml>`` and ``--print_config``. A tool reads
its options, calls what it drives (a benchmark, a report, the servo loop, the episode maker)
and prints what it made; the work itself lives with what it drives."""

from pathlib import Path

from ..data.datamodule import DEFAULT_OBJECTS
from ..data.folders import export_views as export_view_folders
from ..masks import SUPPORT_TOLERANCE_M
from ..servo.controllers import DEFAULT_FINE, HANDOVER_DEG, HANDOVER_M, MIN_VISIBLE_SHARE
from ..servo.loop import DEFAULT_LOOP, LoopConfig
from ..servo.making import make_episodes_file, perturbation_kinds
from ..sim.mitsuba_scene import PathTracing
from .preview import save_contact_sheet
from .reports import copy_sweep_index, markdown_table, sweep_table
from .reports.servo import compare_runs
from .reports.training import training_summary, write_summary
from .servo_run import default_out, run_benchmark
from .sweep import load_sweep, run_sweep_command


def preview(
    out: Path = Path("results/data_preview.png"),
    objects: list[str] = DEFAULT_OBJECTS,
    asset_root: str | None = None,
    image_size: int = 128,
    pairs_per_object: int = 1,
    seed: int = 0,
) -> None:
    """Save a contact sheet of raw and centred pairs.

    Args:
        out: the PNG to write.
        objects: YCB ids or mesh files.
        asset_root: folder of the YCB meshes (default ``$WBVS_YCB_ROOT`` or shared/assets/ycb).
        image_size: px of each tile.
        pairs_per_object: rows per object.
        seed: the views' seed.
    """
    saved = save_contact_sheet(out, objects, asset_root, image_size, pairs_per_object, seed)
    print(f"saved {saved}")


def report_training(
    names: list[str], runs_dir: Path = Path("runs"), out: Path = Path("results/training")
) -> None:
    """Summarise runs/<name> (and runs/init_<name>, a warm start's first phase, if there is
    one) into results/training/summary.{md,csv}.

    Args:
        names: logger names of the runs.
        runs_dir: where the runs are.
        out: folder of the summary.
    """
    write_summary(training_summary(runs_dir, names), out)
    print((out / "summary.md").read_text())


def servo(
    *,
    controller: str,
    ckpt: str | None = None,
    episodes: str = "ycb6.json",
    out: Path | None = None,
    wrist_image_size: int | None = None,
    fine: str = DEFAULT_FINE,
    handover_deg: float = HANDOVER_DEG,
    handover_m: float = HANDOVER_M,
    loop: LoopConfig = DEFAULT_LOOP,
    objects: list[str] | None = None,
    asset_root: str | None = None,
    masks: str = "simulator",
    segmenter: str | None = None,
    support_tolerance_m: float | None = SUPPORT_TOLERANCE_M,
    match_light: bool = True,
    rolls: int = 1,
    min_visible: float = MIN_VISIBLE_SHARE,
    near_start: bool = False,
    world: str = "sapien",
    mitsuba: PathTracing = PathTracing(),
) -> None:
    """Closed-loop servo benchmark of a controller over an episodes file.

    Args:
        controller: one of ours+vs, ours, rpr+vs, rpr, abs+vs, abs, ibvs, features,
            photometric, oracle.
        ckpt: checkpoint of a fit run (ours, rpr, abs and their +vs).
        episodes: episodes JSON (or a packaged name).
        out: default results/servo/<controller>[_<checkpoint's run>]_<episodes>.
        wrist_image_size: the wrist camera's px (default: the episodes file's).
        fine: the fine stage of a +vs controller.
        handover_deg: a +vs controller hands over to the fine stage below this rotation...
        handover_m: ...and this translation of its coarse estimate.
        loop: the servo loop's settings.
        objects: only these objects' episodes.
        asset_root: folder of the YCB meshes.
        masks: simulator (the renderer's, the ceiling), predicted (the segmenter's on every
            image) or predicted-current (the target image keeps the simulator's, as a mask a
            user draws once).
        segmenter: checkpoint of fit -c sweeps/segment.yaml, for predicted masks.
        support_tolerance_m: a predicted mask leaves out what the look's depth puts this near
            the surface the object stands on, or beyond it (masks.off_support; null: keeps it).
        match_light: the learned stage first brings each current image to the target image's
            light (one gain a colour channel, as the object and the scene around it agree).
        rolls: the learned stage's estimate is the mean over this many copies of the current
            view rolled about the centred camera's axis (1: one estimate, as the paper; a
            centred model only).
        min_visible: the learned stage does not act on a look showing less than this share of
            the object's apparent size in the target image (mostly hidden; 0: it always acts).
        near_start: a +vs controller shows the first look to the fine stage first, and hands
            over at once where that stage's evidence puts the camera within twice the
            hand-over thresholds.
        world: the renderer of the episodes: sapien (everything was trained on it) or mitsuba
            (a path tracer, a test domain only; docs/servo.md).
        mitsuba: how the mitsuba world renders (samples a pixel, bounces, the light's size).
    """
    out = out or default_out(controller, episodes, ckpt, masks, world)
    run_benchmark(
        controller,
        episodes,
        out,
        ckpt,
        asset_root,
        loop,
        objects=objects,
        wrist_image_size=wrist_image_size,
        fine=fine,
        handover_deg=handover_deg,
        handover_m=handover_m,
        masks=masks,
        segmenter=segmenter,
        support_tolerance_m=support_tolerance_m,
        match_light=match_light,
        rolls=rolls,
        min_visible=min_visible,
        near_start=near_start,
        world=world,
        tracing=mitsuba,
    )
    print((out / "table.md").read_text())
    print(f"wrote {out}/ (identity.json, episodes.csv, summary.json, table.md, pcs.png, strips)")


def make_episodes(
    *,
    out: Path,
    objects: list[str] | None = None,
    per_object: int | None = None,
    seed: int = 0,
    protocol: str | None = None,
    baseline_deg: tuple[float, float] | None = None,
    perturb: list[str] = [],  # noqa: B006 - read only; the CLI's default
    distractors: tuple[int, int] | None = None,
    candidates: int | None = None,
    base: str | None = None,
    overwrite: bool = False,
    asset_root: str | None = None,
) -> None:
    """Generate a seeded, reachable wide-baseline episodes file, perturbed if asked.

    Args:
        out: the episodes JSON to write.
        objects: YCB ids or mesh files (default: the six of Table I).
        per_object: episodes per object (default: 8).
        seed: the file's seed.
        protocol: hemisphere (Table I, the default) or cns (CNS's benchmark poses, the object
            at 0.4, 0).
        baseline_deg: the start-to-target rotation's range (low, high); default 30 150, or
            3 180 for cns.
        perturb: perturbation kinds, comma-separated or several: light, distractors,
            occluder, noise, intrinsics; episodes take each kind alone, then all, in turn.
        distractors: how many distractors (low, high) an episode with them has (default: 2 5).
        candidates: camera poses tried per object (default: 96).
        base: an episodes file whose episodes (poses, objects, scene) are perturbed instead of
            new ones (then objects, per_object, protocol, baseline_deg and candidates are
            refused).
        overwrite: replace an existing out.
        asset_root: folder of the YCB meshes (distractors are drawn from all of it).
    """
    made = make_episodes_file(
        out,
        objects=objects,
        per_object=per_object,
        seed=seed,
        protocol=protocol,
        baseline_deg=baseline_deg,
        kinds=perturbation_kinds(perturb),
        distractors=distractors,
        candidates=candidates,
        base=base,
        overwrite=overwrite,
        asset_root=asset_root,
    )
    print(f"wrote {made} episodes to {out}")


def export_views(
    *,
    out: Path,
    objects: list[str] = DEFAULT_OBJECTS,
    views_per_object: int = 100,
    image_size: int = 128,
    seed: int = 0,
    asset_root: str | None = None,
    cache_dir: str = "runs/cache",
    overwrite: bool = False,
) -> None:
    """Render a view bank and write it as views folders (transforms.json).

    Args:
        out: one folder per object goes here.
        objects: YCB ids or mesh files.
        views_per_object: views rendered per object.
        image_size: px of the views.
        seed: the bank's seed.
        asset_root: folder of the YCB meshes.
        cache_dir: where the bank is rendered.
        overwrite: replace existing folders.
    """
    folders = export_view_folders(
        out, objects, views_per_object, image_size, seed, asset_root, cache_dir, overwrite
    )
    for folder in folders:
        print(f"wrote {folder}/transforms.json")


def report_servo(runs: list[Path], out: Path = Path("results/servo")) -> None:
    """Compare servo runs: Table I markdown and a PCS plot of them all.

    Args:
        runs: servo run folders.
        out: where summary.md and pcs.png go.
    """
    print(compare_runs(runs, out))


def sweep(
    file: Path,
    add_config: list[str] = [],  # noqa: B006
    set: list[str] = [],  # noqa: A002, B006
    out: Path = Path("runs/sweeps"),
    jobs: int = 1,
    dry_run: bool = False,
    wandb_export: Path | None = None,
) -> None:
    """Run a sweep file's grid of fits locally (or export it as a wandb sweep).

    Args:
        file: a YAML in sweeps/ with a top-level sweep: key.
        add_config: fit configs appended to every point.
        set: KEY=VALUE: replace a grid key's values (VALUE a YAML list or scalar) or set a key
            everywhere.
        out: where the sweep's runs and index go.
        jobs: points run at the same time.
        dry_run: check and print, run nothing.
        wandb_export: write a wandb sweep YAML, run nothing.
    """
    run_sweep_command(load_sweep(file, add_config, set), out, jobs, dry_run, wandb_export)


def report_sweep(sweeps: list[Path], out: Path = Path("results/ablations")) -> None:
    """Copy sweep indexes into results/ablations and print their seed-mean tables.

    Args:
        sweeps: sweep folders (with index.csv).
        out: where the copies go.
    """
    for folder in sweeps:
        copied = copy_sweep_index(folder, out)
        print(f"## {folder.name} ({copied})\n\n{markdown_table(sweep_table(copied))}")

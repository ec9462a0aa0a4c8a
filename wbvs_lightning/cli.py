"""Command line: ``python -m wbvs_lightning <command>``.

``fit``, ``validate``, ``test`` and ``predict`` go to LightningCLI (``-c config.yaml``,
``class_path``/``init_args``, omegaconf interpolation); the other commands are tools.
"""

import argparse
import inspect
import json
import os
import sys
from pathlib import Path

from jsonargparse import ArgumentError

from .configs import LIGHTNING_COMMANDS, lightning_cli
from .data.datamodule import DEFAULT_OBJECTS
from .sim.assets import AssetError

__all__ = ["lightning_cli", "main"]
TOOLS = {
    "preview": "save a contact sheet of raw and centred pairs",
    "bench-data": "print rendered pairs per second, online and bank",
    "bench-train": "print training pairs per second: data only, model only, end to end",
    "report-training": "summarise runs/<name> and runs/init_<name> into results/training",
    "servo": "closed-loop servo benchmark of a controller over an episodes file",
    "make-episodes": "generate a seeded, reachable wide-baseline episodes file",
    "export-views": "render a view bank and write it as views folders (transforms.json)",
    "report-servo": "compare servo runs: Table I markdown and a PCS plot of them all",
    "sweep": "run a sweep file's grid of fits locally (or export it as a wandb sweep)",
    "report-sweep": "copy sweep indexes into results/ablations and print their seed-mean tables",
}


def tool_parser(name: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=f"python -m wbvs_lightning {name}", description=TOOLS[name])


def default_of(function, parameter: str):
    """A parameter's default in the function a tool runs: the one place a tool's default is set."""
    return inspect.signature(function).parameters[parameter].default


def add_defaults(parser: argparse.ArgumentParser, function, names: tuple[str, ...], kind) -> None:
    """``--<name>`` options (``-`` for ``_``) of type ``kind`` defaulting to ``function``'s."""
    for name in names:
        flag = f"--{name.replace('_', '-')}"
        parser.add_argument(flag, type=kind, default=default_of(function, name))


def preview(argv: list[str]) -> None:
    from .data.preview import save_contact_sheet

    parser = tool_parser("preview")
    parser.add_argument("--out", type=Path, default=Path("results/data_preview.png"))
    parser.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS)
    parser.add_argument("--asset-root", default=None)
    add_defaults(parser, save_contact_sheet, ("image_size", "pairs_per_object", "seed"), int)
    args = parser.parse_args(argv)
    out = save_contact_sheet(
        args.out, args.objects, args.asset_root, args.image_size, args.pairs_per_object, args.seed
    )
    print(f"saved {out}")


def bench_data(argv: list[str]) -> None:
    parser = tool_parser("bench-data")
    parser.add_argument("--sizes", type=int, nargs="+", default=[224, 128])
    parser.add_argument("--objects", nargs="+", default=["003_cracker_box", "006_mustard_bottle"])
    parser.add_argument("--pairs", type=int, default=64)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--views-per-object", type=int, default=64)
    args = parser.parse_args(argv)
    from .data.benchmark import run

    run(args.sizes, args.objects, args.pairs, args.workers, args.views_per_object)


def bench_train(argv: list[str]) -> None:
    parser = tool_parser("bench-train")
    parser.add_argument(
        "-c", "--config", action="append", required=True, help="LightningCLI config(s)"
    )
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument(
        "--variants",
        type=Path,
        default=None,
        help="YAML of label: {overrides: [...], threads: N, interop_threads: N}; each is "
        "measured in its own process and one table compares them",
    )
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    parser.add_argument("--interop-threads", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None, help="also write the rates here")
    parser.epilog = "Other arguments are LightningCLI overrides, e.g. --data.batch_size=64"
    args, overrides = parser.parse_known_args(argv)
    from .models.benchmark import compare_variants, measure_training_throughput

    configs = [item for path in args.config for item in ("-c", path)]
    if args.variants is not None:
        print(compare_variants(args.variants, configs + overrides, args.steps))
        return
    import torch

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.interop_threads is not None:
        torch.set_num_interop_threads(args.interop_threads)
    cli = lightning_cli(configs + overrides, run=False)
    rates = measure_training_throughput(cli.model, cli.datamodule, args.steps)
    data = cli.datamodule
    rates |= {"image_size": data.image_size, "batch": data.batch_size}
    rates |= {
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
    }
    print(
        f"device={rates['device']} image_size={data.image_size} batch={data.batch_size} "
        f"threads={rates['threads']}/{rates['interop_threads']}"
    )
    for key in ("data_only", "model_only", "end_to_end"):
        print(f"  {key:<11} {rates[key]:8.1f} pairs/s  {2 * rates[key]:8.1f} img/s")
    if args.json is not None:
        args.json.write_text(json.dumps(rates))


def report_training(argv: list[str]) -> None:
    parser = tool_parser("report-training")
    parser.add_argument("names", nargs="+", help="logger names of the runs")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--out", type=Path, default=Path("results/training"))
    args = parser.parse_args(argv)
    from .reports.training import training_summary, write_summary

    write_summary(training_summary(args.runs_dir, args.names), args.out)
    print((args.out / "summary.md").read_text())


def servo(argv: list[str]) -> None:
    from .servo.controllers import CONTROLLERS, DEFAULT_FINE
    from .servo.fine import FINE_STAGES
    from .servo.loop import LoopConfig
    from .servo.run import default_out, run_benchmark

    loop = LoopConfig()
    parser = tool_parser("servo")
    parser.add_argument("--controller", choices=CONTROLLERS, required=True)
    parser.add_argument("--ckpt", default=None, help="checkpoint of a fit run (ours, rpr, +vs)")
    parser.add_argument(
        "--episodes", default="ycb6.json", help="episodes JSON (or a packaged name)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="default results/servo/<controller>[_<checkpoint's run>]_<episodes>",
    )
    parser.add_argument(
        "--image-size", type=int, default=None, help="wrist camera px (default: the episodes')"
    )
    parser.add_argument("--fine", choices=list(FINE_STAGES), default=DEFAULT_FINE)
    add_defaults(parser, run_benchmark, ("handover_deg", "handover_m"), float)
    parser.add_argument("--max-steps", type=int, default=loop.max_steps)
    parser.add_argument("--coarse-gain", type=float, default=loop.coarse_gain)
    parser.add_argument("--fine-gain", type=float, default=loop.fine_gain)
    parser.add_argument(
        "--backoff",
        type=float,
        nargs="+",
        default=list(loop.backoff),
        help="fractions of an unreachable move tried, largest first",
    )
    parser.add_argument(
        "--min-progress",
        type=lambda text: None if text.lower() == "none" else float(text),
        default=loop.min_progress,
        help="where no back-off is reachable, move to the nearest reachable pose if it closes "
        "this share of the distance to the command ('none': end the episode ik_failed)",
    )
    parser.add_argument("--objects", nargs="+", default=None, help="only these objects' episodes")
    parser.add_argument("--asset-root", default=None)
    args = parser.parse_args(argv)

    # bad settings, episodes, checkpoints or output folders raise the project's errors, which
    # main() prints as one line
    out = args.out or default_out(args.controller, args.episodes, args.ckpt)
    config = LoopConfig(
        max_steps=args.max_steps,
        coarse_gain=args.coarse_gain,
        fine_gain=args.fine_gain,
        backoff=tuple(args.backoff),
        min_progress=args.min_progress,
    )
    summary = run_benchmark(
        args.controller,
        args.episodes,
        out,
        args.ckpt,
        args.asset_root,
        config,
        objects=args.objects,
        image_size=args.image_size,
        fine=args.fine,
        handover_deg=args.handover_deg,
        handover_m=args.handover_m,
    )
    print((out / "table.md").read_text())
    print(f"wrote {out}/ (identity.json, episodes.csv, summary.json, table.md, pcs.png, strips)")
    if summary["overall"]["episodes"] == 0:
        sys.exit(1)


def make_episodes(argv: list[str]) -> None:
    from .servo.episodes import generate_episodes

    parser = tool_parser("make-episodes")
    parser.add_argument("--out", type=Path, required=True, help="the episodes JSON to write")
    parser.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS)
    parser.add_argument("--per-object", type=int, default=8)
    add_defaults(parser, generate_episodes, ("seed",), int)
    parser.add_argument(
        "--baseline-deg",
        type=float,
        nargs=2,
        default=list(default_of(generate_episodes, "baseline_deg")),
        metavar=("LOW", "HIGH"),
    )
    parser.add_argument(
        "--candidates",
        type=int,
        default=default_of(generate_episodes, "candidates"),
        help="camera poses tried per object",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--asset-root", default=None)
    args = parser.parse_args(argv)
    if args.out.exists() and not args.overwrite:
        raise FileExistsError(f"{args.out} exists (pass --overwrite to replace it)")
    from .servo.episodes import save_episodes
    from .sim.assets import is_mesh_path, load_objects
    from .sim.robot import PandaKinematics, RobotSceneConfig

    objects = [str(Path(o).resolve()) if is_mesh_path(o) else o for o in args.objects]
    assets = load_objects(objects, args.asset_root)
    scene = RobotSceneConfig()
    episodes = generate_episodes(
        objects,
        {object_id: asset.center for object_id, asset in zip(objects, assets, strict=True)},
        args.per_object,
        scene,
        PandaKinematics(),
        args.seed,
        baseline_deg=tuple(args.baseline_deg),
        candidates=args.candidates,
    )
    save_episodes(args.out, episodes, scene)
    print(f"wrote {len(episodes)} episodes to {args.out}")


def export_views(argv: list[str]) -> None:
    from .data.folders import export_views as export

    parser = tool_parser("export-views")
    parser.add_argument("--out", type=Path, required=True, help="one folder per object goes here")
    parser.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS)
    add_defaults(parser, export, ("views_per_object", "image_size", "seed"), int)
    parser.add_argument("--asset-root", default=None)
    parser.add_argument(
        "--cache-dir", default=default_of(export, "cache_dir"), help="where the bank is rendered"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing folders")
    args = parser.parse_args(argv)
    folders = export(
        args.out,
        args.objects,
        args.views_per_object,
        args.image_size,
        args.seed,
        args.asset_root,
        args.cache_dir,
        args.overwrite,
    )
    for folder in folders:
        print(f"wrote {folder}/transforms.json")


def report_servo(argv: list[str]) -> None:
    parser = tool_parser("report-servo")
    parser.add_argument("runs", nargs="+", type=Path, help="servo run folders")
    parser.add_argument("--out", type=Path, default=Path("results/servo"))
    args = parser.parse_args(argv)
    from .reports.servo import compare_runs

    print(compare_runs(args.runs, args.out))


def sweep(argv: list[str]) -> None:
    parser = tool_parser("sweep")
    parser.add_argument("file", type=Path, help="a YAML in sweeps/ with a top-level sweep: key")
    parser.add_argument(
        "-c", "--config", action="append", default=[], help="config appended to every point"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replace a grid key's values (VALUE a YAML list or scalar) or set a key everywhere",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/sweeps"))
    parser.add_argument("--jobs", type=int, default=1, help="points run at the same time")
    parser.add_argument("--dry-run", action="store_true", help="check and print, run nothing")
    parser.add_argument(
        "--wandb-export", type=Path, default=None, help="write a wandb sweep YAML, run nothing"
    )
    args = parser.parse_args(argv)
    import yaml

    from .sweep import SweepError, check_command_lines, load_sweep, run_sweep, wandb_definition

    definition = load_sweep(args.file, args.config, args.set)
    if args.jobs < 1:
        raise SweepError(f"--jobs={args.jobs} must be >= 1")
    if args.wandb_export:
        check_command_lines(definition, args.out)
        args.wandb_export.write_text(yaml.safe_dump(wandb_definition(definition)))
        print(
            f"wrote {args.wandb_export}; start it with `wandb sweep {args.wandb_export}` and "
            "run `wandb agent <sweep id>` from the repository root of each machine"
        )
        return
    if args.dry_run:
        check_command_lines(definition, args.out)
        for point in definition.points():
            print(f"{point.name}: fit {' '.join(definition.fit_args(point))}")
        return

    def report(row: dict) -> None:
        median = row.get("rot_err_median", float("nan"))
        print(f"[{row['status']}] {row['point']} val median {median:.1f} deg {row['error']}")

    rows = run_sweep(definition, args.out, args.jobs, on_point=report)
    failed = [row["point"] for row in rows if row["status"] != "finished"]
    print(f"index: {args.out / definition.name}/index.csv ({len(rows) - len(failed)} finished)")
    if failed:
        sys.exit(f"not finished: {', '.join(failed)} (run the same command again to resume)")


def report_sweep(argv: list[str]) -> None:
    parser = tool_parser("report-sweep")
    parser.add_argument("sweeps", nargs="+", type=Path, help="sweep folders (with index.csv)")
    parser.add_argument("--out", type=Path, default=Path("results/ablations"))
    args = parser.parse_args(argv)
    from .reports import copy_sweep_index, markdown_table, sweep_table

    for folder in args.sweeps:
        copied = copy_sweep_index(folder, args.out)
        print(f"## {folder.name} ({copied})\n\n{markdown_table(sweep_table(copied))}")


PACKAGE_DIR = Path(__file__).resolve().parent
# what the project raises for inputs a user can fix (config values, assets, episodes, runs)
USER_ERRORS = (
    ValueError,
    FileNotFoundError,
    FileExistsError,
    PermissionError,
    MemoryError,
    FloatingPointError,
    AssetError,
)


def is_user_error(error: BaseException) -> bool:
    """One of the project's own checks: a ``USER_ERRORS`` kind raised from this package's code
    (the innermost frame is here), not from a library underneath."""
    if not isinstance(error, USER_ERRORS) or error.__traceback__ is None:
        return False
    frame = error.__traceback__
    while frame.tb_next is not None:
        frame = frame.tb_next
    return Path(frame.tb_frame.f_code.co_filename).resolve().is_relative_to(PACKAGE_DIR)


def user_error_message(error: BaseException) -> str | None:
    """The one line for ``error``: the project's own check, also where a library (the config
    parser) wrapped it, or a config parse error; ``None`` for anything unexpected."""
    chain = []
    while error is not None and error not in chain:
        chain.append(error)
        error = error.__cause__ or error.__context__
    for cause in reversed(chain):
        if is_user_error(cause):
            return " ".join(str(cause).split())
    if isinstance(chain[0], ArgumentError):
        return f"{' '.join(str(chain[0]).split())} (see --help)"
    return None


def main(argv: list[str] | None = None) -> None:
    """Run a command; the project's own errors become one line ``error: ...`` and exit status
    2 (``--debug`` or ``WBVS_DEBUG=1`` keeps their traceback); other exceptions propagate."""
    from_command_line = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("WBVS_DEBUG", "") not in ("", "0")
    argv = [arg for arg in argv if arg != "--debug"]
    try:
        run_command(argv, from_command_line)
    except Exception as error:
        message = None if debug else user_error_message(error)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


def run_command(argv: list[str], from_command_line: bool) -> None:
    os.environ.setdefault("WANDB_MODE", "offline")
    # each tool in TOOLS is the function of the same name, with "-" written "_"
    tools = {name: globals()[name.replace("-", "_")] for name in TOOLS}
    if argv and argv[0] in LIGHTNING_COMMANDS:
        if from_command_line:  # LightningCLI reads sys.argv (its prog name), without --debug
            sys.argv = [sys.argv[0], *argv]
        lightning_cli(None if from_command_line else argv)
        return
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in tools:
        lines = "\n".join(
            [
                f"  {name:<16} LightningCLI: -c <config.yaml>, see --help"
                for name in LIGHTNING_COMMANDS
            ]
            + [f"  {name:<16} {text}" for name, text in TOOLS.items()]
        )
        print(f"usage: python -m wbvs_lightning <command> [options]\n\ncommands:\n{lines}")
        sys.exit(0 if argv and argv[0] in ("-h", "--help") else 2)
    tools[argv[0]](argv[1:])

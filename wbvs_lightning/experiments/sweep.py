"""Sweeps: a grid of LightningCLI overrides, run locally point by point or exported to wandb.

A sweep lives under the top-level ``sweep:`` key of a YAML file in ``sweeps/`` (``fit``
accepts and ignores that key, so one file can be both a config override and its sweep)::

    sweep:
      name: lambda                         # run folder <out>/<name>; default: the file's stem
      configs: [sweeps/centering.yaml]     # -c files every point starts from, in order
      grid:                                # the product of these lists, LightningCLI keys
        model.init_args.lambda_geo: [0.0, 0.1, 1.0, 10.0]
        seed_everything: [0, 1, 2]

Each point runs ``python -m wbvs_lightning fit`` in ``<out>/<name>/<point>/`` (resolved
``config.yaml``, ``metrics.csv``, ``checkpoints/``, ``fit.log``, ``point.json``). A finished
point is skipped, an interrupted or failed one is resumed from its ``last.ckpt`` (or restarted),
and ``index.csv`` / ``index.json`` list every point with its status, error and final metrics.
"""

import csv
import hashlib
import itertools
import json
import math
import os
import re
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..files import check_writable, exclusive_lock
from .lightning import ParseOnlyCLI
from .reports.sweeps import METRICS
from .reports.training import validation_rows

SWEEP_KEYS = ("name", "configs", "grid")


class SweepError(ValueError):
    """A sweep file or override that cannot run; raised before any point starts."""


@dataclass(frozen=True)
class Point:
    """One grid point: its values (grid key -> value) and its folder name."""

    values: dict[str, Any]
    name: str


@dataclass(frozen=True)
class Sweep:
    name: str
    configs: list[str]
    grid: dict[str, list]
    fixed: dict[str, Any] = field(default_factory=dict)

    def labels(self) -> dict[str, str]:
        """Each grid key's label in point names and the index: its last component, or the
        whole key where two keys share a last component."""
        shorts = [short_key(key) for key in self.grid]
        return {
            key: short if shorts.count(short) == 1 else key
            for key, short in zip(self.grid, shorts, strict=True)
        }

    def points(self) -> list[Point]:
        labels = self.labels()
        points = []
        for combo in itertools.product(*self.grid.values()):
            values = dict(zip(self.grid, combo, strict=True))
            name = "_".join(f"{labels[k]}-{short_value(v)}" for k, v in values.items())
            points.append(Point(values, name))
        return points

    def run_dir(self, out: Path, point: Point) -> Path:
        return out / self.name / point.name

    def configs_sha256(self) -> str:
        """Digest of the contents of the configs every point starts from, so that a point run
        with an edited config is not taken for the same point."""
        digest = hashlib.sha256()
        for path in self.configs:
            digest.update(path.encode() + b"\0" + Path(path).read_bytes() + b"\0")
        return digest.hexdigest()

    def fit_args(self, point: Point) -> list[str]:
        """The ``fit`` arguments of a point, without the run folder: configs, then the fixed
        overrides, then the point's values."""
        configs = [arg for path in self.configs for arg in ("-c", path)]
        values = {**self.fixed, **point.values}
        return configs + [f"--{key}={format_value(value)}" for key, value in values.items()]


def short_key(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def short_value(value: Any) -> str:
    """A value in a folder name: a file's stem, a class path's class name, only ``[\\w.+-]``."""
    text = format_value(value)
    if isinstance(value, str):
        text = Path(text).stem if "/" in text else text.rsplit(".", 1)[-1]
    return re.sub(r"[^\w.+-]", "_", text)


def format_value(value: Any) -> str:
    """A value as LightningCLI reads it on the command line (YAML)."""
    if isinstance(value, str):
        return value
    return json.dumps(value)


def load_sweep(path: str | Path, extra_configs: list[str] = (), overrides: list[str] = ()) -> Sweep:
    """Read and check a sweep file. ``extra_configs`` are appended to its ``configs``;
    ``overrides`` are ``KEY=VALUE`` (YAML): a grid key gets VALUE as its list of values
    (a scalar becomes one value), any other key is set for every point."""
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"sweep file {path} not found")
    document = yaml.safe_load(path.read_text()) or {}
    if "sweep" not in document:
        raise SweepError(
            f"{path} has no top-level 'sweep:' key (a config for fit, not a sweep); "
            "see the sweep files in sweeps/ for the format"
        )
    spec = document["sweep"] or {}
    unknown = sorted(set(spec) - set(SWEEP_KEYS))
    if unknown:
        raise SweepError(
            f"{path}: unknown key sweep.{unknown[0]}; a sweep has {', '.join(SWEEP_KEYS)}"
        )
    configs = [str(c) for c in spec.get("configs") or []] + list(extra_configs)
    for config in configs:
        if not Path(config).is_file():
            raise SweepError(
                f"{path}: sweep.configs file {config} not found (paths are relative to the "
                "directory you launch from, normally the repository root)"
            )
    grid = dict(spec.get("grid") or {})
    if not grid:
        raise SweepError(f"{path}: sweep.grid is empty; give at least one key and its values")
    fixed = {}
    for override in overrides:
        key, sep, text = override.partition("=")
        if not sep or not key:
            raise SweepError(f"--set {override!r} must be KEY=VALUE")
        value = yaml.safe_load(text)
        if key in grid:
            grid[key] = value if isinstance(value, list) else [value]
        else:
            fixed[key] = value
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{path}: sweep.grid.{key} must be a non-empty list of values")
        written = [format_value(value) for value in values]
        twice = sorted({value for value in written if written.count(value) > 1})
        if twice:
            raise SweepError(
                f"{path}: sweep.grid.{key} lists {twice[0]} twice, which would run one point "
                "twice; give each value once"
            )
    return Sweep(spec.get("name") or path.stem, configs, grid, fixed)


def run_location_args(out: Path, sweep: Sweep, point: Point) -> list[str]:
    """Put the run in ``out/<sweep>/<point>`` (the logger's save_dir / name / version)."""
    return [
        f"--trainer.logger.init_args.save_dir={out}",
        f"--trainer.logger.init_args.name={sweep.name}",
        f"--trainer.logger.init_args.version={point.name}",
    ]


def check_command_lines(sweep: Sweep, out: Path) -> None:
    """Parse and instantiate every point's command line with the CLI (nothing is trained), so
    an unknown key or bad value fails before anything is launched."""

    warnings.filterwarnings("ignore", "LightningCLI's args parameter is intended")
    parser = None
    for point in sweep.points():
        args = sweep.fit_args(point) + run_location_args(out, sweep, point)
        try:
            if parser is None:
                parser = ParseOnlyCLI(args).parser
            parser.instantiate(parser.parse_args(args))
        except (Exception, SystemExit) as error:  # jsonargparse exits on a parse error
            raise SweepError(f"sweep {sweep.name}, point {point.name}: {error}") from error


def wandb_definition(sweep: Sweep) -> dict:
    """A wandb grid sweep running the same points: each agent calls our ``fit`` with the
    point's values as ``${args}`` (``--key=value``) and logs to wandb."""
    configs = [arg for path in [*sweep.configs, "sweeps/wandb.yaml"] for arg in ("-c", path)]
    fixed = [f"--{key}={format_value(value)}" for key, value in sweep.fixed.items()]
    return {
        "name": sweep.name,
        "method": "grid",
        "metric": {"name": "val/rot_err_median", "goal": "minimize"},
        "parameters": {key: {"values": values} for key, values in sweep.grid.items()},
        "command": [
            "${env}",
            "${interpreter}",
            "-m",
            "wbvs_lightning",
            "fit",
            *configs,
            *fixed,
            "${args}",
        ],
    }


def read_point_state(run_dir: Path) -> dict:
    state_file = run_dir / "point.json"
    return json.loads(state_file.read_text()) if state_file.is_file() else {}


def write_point_state(run_dir: Path, state: dict) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    temporary = run_dir / "point.json.tmp"
    temporary.write_text(json.dumps(state, indent=1))
    temporary.replace(run_dir / "point.json")


def final_metrics(run_dir: Path) -> dict[str, float]:
    """The last validation of a run, its best median and the last training feature spread
    (which shows a collapse), from its ``metrics.csv``."""

    path = run_dir / "metrics.csv"
    if not path.is_file():
        return {}
    metrics: dict[str, float] = {}
    validations = validation_rows(run_dir)
    if validations:
        metrics = {key: validations[-1][key] for key in METRICS if key in validations[-1]}
        metrics["best_rot_err_median"] = min(row["rot_err_median"] for row in validations)
        metrics["step"] = int(validations[-1]["step"]) + 1
    with open(path) as handle:
        spread = [row.get("train/feature_std") for row in csv.DictReader(handle)]
    spread = [value for value in spread if value]
    if spread:
        metrics["feature_std"] = float(spread[-1])
    return metrics


def error_summary(log: Path, lines: int = 6) -> str:
    if not log.is_file():
        return ""
    tail = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return " | ".join(tail[-lines:])


def run_point(
    sweep: Sweep,
    point: Point,
    out: Path,
    python: str = sys.executable,
    threads: int | None = None,
) -> dict:
    """Run (or resume, or skip) one point; returns its index row. Never raises for a crash of
    the run itself: that is recorded as ``status: failed`` with the end of its log."""
    run_dir = sweep.run_dir(out, point)
    fit_args = sweep.fit_args(point)
    state = read_point_state(run_dir)
    if state.get("status") == "finished":
        return index_row(sweep, point, run_dir, state)
    args = fit_args + run_location_args(out, sweep, point)
    last = run_dir / "checkpoints" / "last.ckpt"
    resumed = last.is_file()
    if resumed:
        args.append(f"--ckpt_path={last}")
    state = {
        "fit_args": fit_args,
        "configs_sha256": sweep.configs_sha256(),
        "status": "running",
        "resumed": resumed,
        "started": time.time(),
    }
    write_point_state(run_dir, state)
    env = dict(os.environ)
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    log = run_dir / "fit.log"
    start = time.perf_counter()
    with open(log, "a") as handle:
        handle.write(f"$ {python} -m wbvs_lightning fit {' '.join(args)}\n")
        handle.flush()
        code = subprocess.call(
            [python, "-m", "wbvs_lightning", "fit", *args], stdout=handle, stderr=handle, env=env
        )
    state["wall_s"] = state.get("wall_s", 0.0) + time.perf_counter() - start
    if code == 0 and last.is_file():
        state["status"], state["error"] = "finished", ""
    else:
        state["status"] = "failed"
        state["error"] = f"exit code {code}: {error_summary(log)}"
    write_point_state(run_dir, state)
    return index_row(sweep, point, run_dir, state)


def index_row(sweep: Sweep, point: Point, run_dir: Path, state: dict) -> dict:
    row = {"point": point.name, "status": state.get("status", "pending")}
    labels = sweep.labels()
    row.update({labels[key]: value for key, value in point.values.items()})
    row.update(final_metrics(run_dir))
    row["wall_s"] = round(state.get("wall_s", math.nan), 1)
    row["error"] = state.get("error", "")
    row["run_dir"] = str(run_dir)
    row["command"] = "python -m wbvs_lightning fit " + " ".join(sweep.fit_args(point))
    return row


def write_index(folder: Path, rows: list[dict]) -> None:
    """Write ``index.json`` and ``index.csv``, keeping the rows of points that an earlier,
    wider launch into the same folder ran (e.g. other seeds)."""
    folder.mkdir(parents=True, exist_ok=True)
    previous = folder / "index.json"
    names = {row["point"] for row in rows}
    try:
        earlier = json.loads(previous.read_text()) if previous.is_file() else []
    except json.JSONDecodeError:  # written by a version that could leave it half-written
        earlier = []
    rows = [row for row in earlier if row["point"] not in names] + rows
    temporary = folder / "index.json.tmp"
    temporary.write_text(json.dumps(rows, indent=1))
    fields = list(dict.fromkeys(key for row in rows for key in row))
    with open(folder / "index.csv.tmp", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    (folder / "index.csv.tmp").replace(folder / "index.csv")
    temporary.replace(previous)


def run_sweep(
    sweep: Sweep,
    out: Path,
    jobs: int = 1,
    python: str = sys.executable,
    on_point: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Check every point, then run them ``jobs`` at a time; the index is rewritten after
    each point, so it is current even if the sweep is stopped. The sweep's folder is locked
    while it runs (a second run of it stops, naming the first's process)."""
    check_command_lines(sweep, out)
    folder = out / sweep.name
    check_writable(folder, "--out")
    with exclusive_lock(folder / ".lock", f"the sweep folder {folder}"):
        return _run_points(sweep, out, jobs, python, on_point)


def _run_points(
    sweep: Sweep, out: Path, jobs: int, python: str, on_point: Callable[[dict], None] | None
) -> list[dict]:
    points = sweep.points()
    digest = sweep.configs_sha256()
    rows = {}
    for point in points:
        run_dir = sweep.run_dir(out, point)
        state = read_point_state(run_dir)
        if state and state.get("fit_args") != sweep.fit_args(point):
            raise SweepError(
                f"{run_dir} holds a run with other arguments "
                f"({' '.join(state.get('fit_args', []))}); pass another --out to keep it"
            )
        if state and state.get("configs_sha256") != digest:
            raise SweepError(
                f"{run_dir} holds a run made with other contents of {', '.join(sweep.configs)} "
                "(edited since); pass another --out to keep it"
            )
        rows[point.name] = index_row(sweep, point, run_dir, state)
    lock = threading.Lock()
    stop = threading.Event()
    threads = max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None

    def work(point: Point) -> None:
        if stop.is_set():
            return
        row = run_point(sweep, point, out, python, threads)
        with lock:
            rows[point.name] = row
            write_index(out / sweep.name, list(rows.values()))
            if on_point:
                on_point(row)

    write_index(out / sweep.name, list(rows.values()))
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(work, p) for p in points]
        try:
            for future in futures:
                future.result()
        except KeyboardInterrupt:  # the running fits get it too and save their state
            stop.set()
            pool.shutdown(cancel_futures=True)
            raise
    return list(rows.values())


def run_sweep_command(
    definition: Sweep,
    out: Path,
    jobs: int = 1,
    dry_run: bool = False,
    wandb_export: Path | None = None,
) -> None:
    """The ``sweep`` tool: run ``definition``'s grid into ``out`` with ``jobs`` fits at a time,
    or only check and print it (``dry_run``), or write it as a wandb sweep (``wandb_export``)."""
    if jobs < 1:
        raise SweepError(f"--jobs={jobs} must be >= 1")
    if wandb_export:
        check_command_lines(definition, out)
        wandb_export.write_text(yaml.safe_dump(wandb_definition(definition)))
        print(
            f"wrote {wandb_export}; start it with `wandb sweep {wandb_export}` and "
            "run `wandb agent <sweep id>` from the repository root of each machine"
        )
        return
    if dry_run:
        check_command_lines(definition, out)
        for point in definition.points():
            print(f"{point.name}: fit {' '.join(definition.fit_args(point))}")
        return

    def report(row: dict) -> None:
        median = row.get("rot_err_median", float("nan"))
        print(f"[{row['status']}] {row['point']} val median {median:.1f} deg {row['error']}")

    rows = run_sweep(definition, out, jobs, on_point=report)
    failed = [row["point"] for row in rows if row["status"] != "finished"]
    print(f"index: {out / definition.name}/index.csv ({len(rows) - len(failed)} finished)")
    if failed:
        raise SystemExit(
            f"not finished: {', '.join(failed)} (run the same command again to resume)"
        )

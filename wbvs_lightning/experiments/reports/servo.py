"""Servo results: a benchmark run's files (per-episode CSV, summary JSON, markdown tables per
object and initial rotation band, PCS-vs-tolerance plot, labelled trajectory strips), the
comparison of runs (``report-servo``), and the notebook's PCS curves read from
``results/servo/<run>/episodes.csv`` (its Tables I and II: ``paper``)."""

import csv
import json
import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pandas as pd

from ...perturbations import PERTURBATION_KINDS
from ...servo.loop import EpisodeResult
from ...servo.metrics import cns_success, pcs, strict_success, vitvs_success
from .tables import markdown_table

CSV_FIELDS = [f.name for f in fields(EpisodeResult) if f.name not in ("views", "step_adds")]
NUMERIC = {
    "episode_id": int,
    "steps": int,
    "backoffs": int,
    **{
        name: float
        for name in CSV_FIELDS
        if name.endswith(("_ms", "_deg", "_m")) or name in ("add", "add_s", "start_add", "end_ncc")
    },
}
TOLERANCES = np.linspace(0.0, 0.10, 101)
PCS_EPS = (0.01, 0.03, 0.05)
BANDS_DEG = ((0, 30), (30, 60), (60, 120), (120, 180))


class ResultsFileError(ValueError):
    """An ``episodes.csv`` damaged somewhere other than its last row."""


def read_results(path: Path, repair: bool = False) -> list[dict]:
    """Rows of an ``episodes.csv`` (numbers parsed), or ``[]`` if it does not exist yet. A
    half-written last row (a killed run) is dropped, and with ``repair`` cut from the file.
    Columns that an older version did not write read as NaN (numbers) or ``""``."""
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        text = handle.read()
    reader = csv.DictReader(text.splitlines())
    rows = list(reader)
    written = [k for k in CSV_FIELDS if k in (reader.fieldnames or [])]
    legacy = {k: (float("nan") if k in NUMERIC else "") for k in CSV_FIELDS if k not in written}
    parsed = []
    for number, row in enumerate(rows):
        try:
            if None in row or any(row.get(k) in (None, "") for k in written if k != "stages"):
                raise ValueError("missing fields")
            parsed.append(legacy | {k: NUMERIC.get(k, str)(row[k]) for k in written})
        except ValueError as error:
            if number < len(rows) - 1:
                raise ResultsFileError(
                    f"{path} row {number + 2} is damaged ({error}): delete that row to resume"
                ) from error
            if repair:
                kept = text.splitlines(keepends=True)[: number + 1]
                path.write_text("".join(kept))
    return parsed


def append_result(path: Path, result: EpisodeResult) -> None:
    """Append one episode (writing the header first); each finished episode is on disk at once.
    A file of an older version's columns is first rewritten in today's (theirs kept, the new
    ones empty or NaN)."""
    new = not path.is_file()
    if not new:
        with open(path, newline="") as handle:
            header = handle.readline().strip()
        if header != ",".join(CSV_FIELDS):
            rows = read_results(path)
            temporary = path.with_suffix(".csv.partial")
            with open(temporary, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS)
                writer.writeheader()
                writer.writerows(rows)
            temporary.replace(path)
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS)
        if new:
            writer.writeheader()
        row = asdict(result)
        writer.writerow({k: row[k] for k in CSV_FIELDS})


def _share(selected: list[dict], criterion, extra: tuple[str, ...]) -> float:
    """The share of ``selected`` episodes meeting ``criterion(translation error, rotation
    error, *extra fields)``; NaN where a row predates one of the ``extra`` columns."""
    if any(math.isnan(r[k]) for r in selected for k in extra):
        return math.nan
    return float(
        np.mean(
            [
                criterion(r["translation_error_m"], r["rotation_error_deg"], *(r[k] for k in extra))
                for r in selected
            ]
        )
    )


def _block(selected: list[dict]) -> dict:
    add = np.array([r["add"] for r in selected])
    steps = sum(r["steps"] for r in selected)
    coarse = sum(r["stages"].count("C") for r in selected)
    per_step = {
        key: sum(np.nan_to_num(r[f"{key}_ms"]) for r in selected) / max(steps, 1)
        for key in ("render", "segment", "estimate", "ik")
    }
    coarse_estimate = sum(r["coarse_estimate_ms"] for r in selected) / max(coarse, 1)
    sensing = per_step["render"] + per_step["segment"]
    step_ms = sensing + per_step["estimate"] + per_step["ik"]
    return {
        "episodes": len(selected),
        **{f"pcs_{eps}": float(pcs(add, eps)) for eps in PCS_EPS},
        "strict_success": _share(selected, strict_success, ()),
        "cns_success": _share(selected, cns_success, ("target_distance_m",)),
        "vitvs_success": _share(selected, vitvs_success, ("start_translation_m", "baseline_deg")),
        "add_mean": float(add.mean()),
        "add_median": float(np.median(add)),
        "add_s_mean": float(np.mean([r["add_s"] for r in selected])),
        "rotation_error_deg_median": float(np.median([r["rotation_error_deg"] for r in selected])),
        "translation_error_m_median": float(
            np.median([r["translation_error_m"] for r in selected])
        ),
        "steps_mean": float(steps / len(selected)),
        "coarse_steps_mean": float(coarse / len(selected)),
        "fallbacks": sum(r["stages"].count("FC") for r in selected),
        "backoffs": sum(r["backoffs"] for r in selected),
        "ik_failed": sum(r["status"] == "ik_failed" for r in selected),
        "lost_object": sum(r["status"] == "lost_object" for r in selected),
        "converged": sum(r["status"] == "converged" for r in selected),
        "uncertain": sum(r["status"] == "uncertain" for r in selected),
        "render_ms": per_step["render"],
        "segment_ms": per_step["segment"],
        "estimate_ms": per_step["estimate"],
        "ik_ms": per_step["ik"],
        "coarse_step_ms": (sensing + coarse_estimate + per_step["ik"] if coarse else float("nan")),
        "loop_hz": 1000.0 / step_ms if step_ms > 0 else float("nan"),
    }


def summarise(rows: list[dict]) -> dict:
    """Per object, per initial rotation band and overall: PCS_0.01/0.03/0.05, strict success,
    ADD and ADD-S, errors, steps, back-offs, failures and time per step (ms) with the loop
    rate. ``coarse_step_ms`` is render (+ segmentation) + coarse estimate + IK of a coarse
    step."""
    objects = sorted({r["object_id"] for r in rows})
    bands = {}
    for low, high in BANDS_DEG:
        inside = [
            r for r in rows if low <= r["baseline_deg"] < high or r["baseline_deg"] == high == 180
        ]
        if inside:
            bands[f"{low}-{high}"] = _block(inside)
    return {
        "per_object": {o: _block([r for r in rows if r["object_id"] == o]) for o in objects},
        "per_band_deg": bands,
        "per_perturbation": {
            name: _block(chosen) for name, chosen in by_perturbation(rows).items()
        },
        "overall": _block(rows),
    }


def by_perturbation(rows: list[dict]) -> dict[str, list[dict]]:
    """Episodes grouped by their perturbation kinds: ``none``, each kind alone, every other
    set as recorded (``all``: every kind of the file together), then ``with <kind>``: every
    episode that has the kind. Empty when no episode is perturbed (an ideal-scene file, or
    rows from before the column)."""
    names = [r.get("perturbations") or "none" for r in rows]
    if all(name == "none" for name in names):
        return {}

    def order(name: str) -> tuple:
        kinds = name.split("+")
        indices = [PERTURBATION_KINDS.index(k) for k in kinds if k in PERTURBATION_KINDS]
        return (name != "none", len(kinds), indices)

    known = [
        n
        for n in dict.fromkeys(names)
        if n == "none" or all(k in PERTURBATION_KINDS for k in n.split("+"))
    ]
    present = {k for n in known for k in n.split("+")} - {"none"}

    def label(name: str) -> str:
        return "all" if len(present) > 1 and set(name.split("+")) == present else name

    groups = {
        label(n): [r for r, m in zip(rows, names, strict=True) if m == n]
        for n in sorted(known, key=order)
    }
    for kind in PERTURBATION_KINDS:
        having = [r for r, m in zip(rows, names, strict=True) if kind in m.split("+")]
        if having and len(having) != len(groups.get(kind, [])):
            groups[f"with {kind}"] = having
    return groups


TABLE_COLUMNS = [
    ("episodes", "{}", "episodes"),
    ("PCS_0.01", "{:.2f}", "pcs_0.01"),
    ("PCS_0.03", "{:.2f}", "pcs_0.03"),
    ("PCS_0.05", "{:.2f}", "pcs_0.05"),
    ("strict", "{:.2f}", "strict_success"),
    ("CNS", "{:.2f}", "cns_success"),
    ("ViT-VS", "{:.2f}", "vitvs_success"),
    ("ADD mean (cm)", "{:.2f}", "add_mean", 100),
    ("ADD median (cm)", "{:.2f}", "add_median", 100),
    ("ADD-S mean (cm)", "{:.2f}", "add_s_mean", 100),
    ("rot. err. median (deg)", "{:.2f}", "rotation_error_deg_median"),
    ("steps", "{:.1f}", "steps_mean"),
    ("back-offs", "{}", "backoffs"),
    ("IK failed", "{}", "ik_failed"),
    ("coarse step (ms)", "{:.0f}", "coarse_step_ms"),
]


def blocks_table(blocks: dict[str, dict], first: str) -> str:
    """One row per block (a summary ``_block``) with the columns of ``TABLE_COLUMNS``."""
    frame = pd.DataFrame(
        [
            {first: name}
            | {
                column[0]: block[column[2]] * (column[3] if len(column) > 3 else 1)
                for column in TABLE_COLUMNS
            }
            for name, block in blocks.items()
        ]
    )
    return markdown_table(frame, {column[0]: column[1] for column in TABLE_COLUMNS}, index=False)


def write_reports(out: Path, rows: list[dict], controller: str) -> dict:
    summary = summarise(rows)
    summary["controller"] = controller
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    overall = summary["overall"]
    timing = (
        f"Time per step (ms): render {overall['render_ms']:.1f}, segmentation "
        f"{overall['segment_ms']:.1f}, estimate "
        f"{overall['estimate_ms']:.1f}, IK {overall['ik_ms']:.1f}; loop "
        f"{overall['loop_hz']:.1f} Hz; a coarse step {overall['coarse_step_ms']:.1f} ms."
    )
    text = "\n\n".join(
        [
            f"Controller: {controller}",
            blocks_table({**summary["per_object"], "overall": overall}, "object").rstrip(),
            blocks_table(summary["per_band_deg"], "initial rotation (deg)").rstrip(),
            *(
                [blocks_table(summary["per_perturbation"], "perturbation").rstrip()]
                if summary["per_perturbation"]
                else []
            ),
            timing,
        ]
    )
    (out / "table.md").write_text(text + "\n")
    plot_pcs(out / "pcs.png", {controller: np.array([r["add"] for r in rows])})
    return summary


def plot_pcs(path: Path, adds: dict[str, np.ndarray]) -> None:
    """PCS over ADD tolerances 0-10 cm, one curve per run; the legend sits outside the axes so
    that it hides no curve, and each curve has its own line style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = ["-", "--", "-.", ":"]
    width = 4.5 + 0.07 * max(len(name) for name in adds)  # room for the legend beside
    figure, axis = plt.subplots(figsize=(width, 3.4))
    for index, (name, add) in enumerate(adds.items()):
        axis.plot(
            TOLERANCES * 100, pcs(add, TOLERANCES), styles[index % len(styles)], label=name, lw=1.6
        )
    axis.set_xlabel("ADD tolerance (cm)")
    axis.set_ylabel("PCS")
    axis.set_ylim(0, 1.02)
    axis.grid(alpha=0.3)
    axis.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def save_strip(path: Path, result: EpisodeResult, frames: int = 8, size: int = 128) -> None:
    """Target, start and up to ``frames - 2`` steps (evenly chosen, the last always) side by
    side at ``size`` px, each labelled with its step and ADD."""
    import cv2

    steps = len(result.views) - 2
    chosen = np.unique(np.linspace(1, steps, min(steps, frames - 2)).round().astype(int))
    tiles = [(result.views[0], "target"), (result.views[1], "start")] + [
        (result.views[1 + i], f"step {i}") for i in (chosen if steps else [])
    ]
    adds = [None] + list(result.step_adds)
    images = []
    for index, (view, label) in enumerate(tiles):
        image = cv2.resize(view.rgb, (size, size), interpolation=cv2.INTER_AREA)
        add = adds[0 if index == 0 else (1 if index == 1 else 1 + chosen[index - 2])]
        for row, text in enumerate([label] + ([] if add is None else [f"ADD {100 * add:.1f} cm"])):
            origin = (3, 12 + 12 * row)
            cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2)
            cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1)
        images.append(image)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(images, axis=1), cv2.COLOR_RGB2BGR))


def compare_runs(run_dirs: list[Path], out: Path) -> str:
    """Table I: one row per run (its overall figures), then PCS_0.03 per object (rows) and run
    (columns), and a PCS-vs-tolerance plot of all runs; written to ``out/summary.md`` and
    ``out/pcs.png``."""
    runs = {d.name: read_results(d / "episodes.csv") for d in run_dirs}
    runs = {name: rows for name, rows in runs.items() if rows}
    if not runs:
        raise FileNotFoundError(f"no episodes.csv under {[str(d) for d in run_dirs]}")
    summaries = {name: summarise(rows) for name, rows in runs.items()}
    overall = blocks_table({n: s["overall"] for n, s in summaries.items()}, "run")
    objects = sorted({o for s in summaries.values() for o in s["per_object"]})
    per_object = pd.DataFrame(
        {
            name: [s["per_object"].get(o, {}).get("pcs_0.03", math.nan) for o in objects]
            for name, s in summaries.items()
        },
        index=objects,
    )
    per_object = markdown_table(per_object, dict.fromkeys(summaries, "{:.2f}"))
    table = f"{overall}\nPCS_0.03 per object:\n\n{per_object}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.md").write_text(table)
    plot_pcs(
        out / "pcs.png", {name: np.array([r["add"] for r in rows]) for name, rows in runs.items()}
    )
    return table


def servo_episodes(results: Path, run: str) -> list[dict]:
    """The episode rows of ``results/servo/<run>/episodes.csv``."""
    path = results / "servo" / run / "episodes.csv"
    rows = read_results(path)
    if not rows:
        raise FileNotFoundError(
            f"{path} not found or empty: run python -m wbvs_lightning servo --out {path.parent}"
        )
    return rows


def run_names(runs: str | list[str]) -> list[str]:
    """A label's servo runs: one folder name, or several (one per training seed)."""
    return [runs] if isinstance(runs, str) else list(runs)


def pcs_curves(results: Path, runs: dict[str, str | list[str]]) -> dict[str, np.ndarray]:
    """PCS at each ADD tolerance of ``TOLERANCES`` (0-10 cm), per labelled run (the episodes of
    a label's several runs pooled)."""
    curves = {}
    for label, label_runs in runs.items():
        adds = [row["add"] for run in run_names(label_runs) for row in servo_episodes(results, run)]
        curves[label] = pcs(np.array(adds), TOLERANCES)
    return curves

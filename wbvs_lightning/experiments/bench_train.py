"""Training throughput, end to end and with data loading removed (a benchmark, not a test)."""

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import yaml

from .lightning import lightning_cli

VARIANT_KEYS = {"overrides", "threads", "interop_threads"}


class BenchmarkError(ValueError):
    """A variants file that cannot be measured."""


def load_variants(path: Path) -> dict[str, dict]:
    """``label: {overrides: [--key=value, ...], threads: N, interop_threads: N}`` (all optional)."""
    try:
        variants = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as error:
        raise BenchmarkError(f"cannot read the variants file {path} ({error})") from None
    if not isinstance(variants, dict) or not variants:
        raise BenchmarkError(f"{path} must map each variant's label to its settings")
    for label, spec in variants.items():
        spec = variants[label] = spec or {}
        unknown = set(spec) - VARIANT_KEYS if isinstance(spec, dict) else {"(not a mapping)"}
        if unknown:
            raise BenchmarkError(
                f"variant {label!r} in {path} has unknown keys {sorted(unknown)}; use "
                f"{sorted(VARIANT_KEYS)}"
            )
    return variants


def variant_command(spec: dict, base_args: list[str], steps: int, out: Path) -> list[str]:
    command = [sys.executable, "-m", "wbvs_lightning", "bench-train", f"--steps={steps}"]
    command.append(f"--json_out={out}")
    for key in ("threads", "interop_threads"):
        if spec.get(key) is not None:
            command.append(f"--{key}={spec[key]}")
    return [*command, "--", *base_args, *spec.get("overrides", [])]


def compare_variants(path: Path, base_args: list[str], steps: int) -> str:
    """Measure every variant of ``path`` in a fresh process (threads and compiled graphs do not
    leak between them) and return one markdown table of pairs/s and img/s, with each variant's
    model-only rate relative to the first's."""
    import pandas as pd

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for index, (label, spec) in enumerate(load_variants(path).items()):
            out = Path(folder) / f"{index}.json"
            done = subprocess.run(variant_command(spec, base_args, steps, out), text=True)
            if done.returncode != 0 or not out.exists():
                raise BenchmarkError(
                    f"variant {label!r} failed (exit {done.returncode}); see above"
                )
            rates = json.loads(out.read_text())
            rows.append(
                {
                    "variant": label,
                    "px": rates["image_size"],
                    "threads": f"{rates['threads']}/{rates['interop_threads']}",
                    **{
                        f"{key} pairs/s": rates[key]
                        for key in ("data_only", "model_only", "end_to_end")
                    },
                    "model img/s": 2 * rates["model_only"],
                    "end to end / model": rates["end_to_end"] / rates["model_only"],
                }
            )
    table = pd.DataFrame(rows)
    table["model x first"] = table["model_only pairs/s"] / table["model_only pairs/s"].iloc[0]
    return table.to_markdown(index=False, floatfmt=".2f")


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def measure_training_throughput(model, datamodule, steps: int, warmup: int = 3) -> dict[str, float]:
    """Pairs per second of (a) the data pipeline alone, (b) optimisation steps on pre-rendered
    batches held in memory, (c) both together, as ``fit`` runs them (same loader, same step)."""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model = model.to(device).train()
    model.log = model.log_dict = lambda *args, **kwargs: None  # no trainer here
    optimizer = model.optimizer_factory(model.parameters())
    datamodule.prepare_data()
    datamodule.setup("fit")

    def optimise(batch: dict) -> None:
        loss = model.training_step(_to(batch, device), 0)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def synchronise() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize()

    loader = datamodule.train_dataloader()
    if len(loader) < warmup + steps:
        raise BenchmarkError(
            f"an epoch has {len(loader)} batches, fewer than the {warmup} warm-up + {steps} "
            "measured steps (raise data.train_pairs or lower --steps)"
        )
    iterator = iter(loader)
    batches = [next(iterator) for _ in range(warmup + steps)]
    pairs = sum(len(b["pose"]) for b in batches[warmup:])
    start = time.perf_counter()
    for _ in range(steps):
        next(iterator, None)
    data_rate = pairs / (time.perf_counter() - start)

    for batch in batches[:warmup]:
        optimise(batch)
    synchronise()
    start = time.perf_counter()
    for batch in batches[warmup:]:
        optimise(batch)
    synchronise()
    model_rate = pairs / (time.perf_counter() - start)

    datamodule._datasets.clear()
    iterator = iter(datamodule.train_dataloader())
    for _ in range(warmup):
        optimise(next(iterator))
    synchronise()
    start, count = time.perf_counter(), 0
    for _ in range(steps):
        batch = next(iterator)
        optimise(batch)
        count += len(batch["pose"])
    synchronise()
    return {
        "data_only": data_rate,
        "model_only": model_rate,
        "end_to_end": count / (time.perf_counter() - start),
        "device": device.type,
    }


def measure_fit(
    fit_args: list[str], steps: int, threads: int | None = None, interop_threads: int | None = None
) -> dict:
    """``measure_training_throughput`` of the fit ``fit_args`` (LightningCLI arguments) in this
    process, with its ``image_size``, ``batch`` and the ``threads`` / ``interop_threads`` used
    (``None``: torch's own)."""
    if threads is not None:
        torch.set_num_threads(threads)
    if interop_threads is not None:
        torch.set_num_interop_threads(interop_threads)
    cli = lightning_cli(fit_args, run=False)
    rates = measure_training_throughput(cli.model, cli.datamodule, steps)
    rates |= {"image_size": cli.datamodule.image_size, "batch": cli.datamodule.batch_size}
    return rates | {
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
    }

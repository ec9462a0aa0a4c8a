"""Training throughput, end to end and with data loading removed (a benchmark, not a test)."""

import time

import torch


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

    iterator = iter(datamodule.train_dataloader())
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

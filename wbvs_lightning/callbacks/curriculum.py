"""A curriculum over the pair baseline: training starts on near pairs and widens to wide ones."""

from dataclasses import replace

import lightning as L


class BaselineCurriculum(L.Callback):
    """Raise the training pairs' ``max_angle_deg`` linearly from ``start_deg`` to ``end_deg``
    over the first ``ramp_fraction`` of ``max_steps``, updated every ``every_n_steps``.

    The change reaches the dataset at once with ``num_workers=0``; worker processes see it from
    the next epoch, when their copy of the dataset is made.
    """

    def __init__(
        self,
        start_deg: float = 45.0,
        end_deg: float = 180.0,
        ramp_fraction: float = 0.5,
        every_n_steps: int = 25,
    ) -> None:
        if not 0 < start_deg <= end_deg <= 180:
            raise ValueError(
                f"curriculum start_deg={start_deg}, end_deg={end_deg}: need 0 < start <= end <= 180"
            )
        if not 0 < ramp_fraction <= 1:
            raise ValueError(f"curriculum ramp_fraction={ramp_fraction} must lie in (0, 1]")
        self.start_deg, self.end_deg = start_deg, end_deg
        self.ramp_fraction, self.every_n_steps = ramp_fraction, every_n_steps

    def max_angle(self, step: int, max_steps: int) -> float:
        ramp = max(1.0, self.ramp_fraction * max_steps)
        return self.start_deg + (self.end_deg - self.start_deg) * min(1.0, step / ramp)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module, batch, batch_idx: int) -> None:
        if trainer.global_step % self.every_n_steps:
            return
        if trainer.max_steps is None or trainer.max_steps < 0:
            raise ValueError("BaselineCurriculum needs trainer.max_steps to be set")
        dataset = trainer.datamodule.dataset("train")
        angle = self.max_angle(trainer.global_step, trainer.max_steps)
        dataset.pair = replace(
            dataset.pair, max_angle_deg=max(angle, dataset.pair.min_angle_deg + 1)
        )
        pl_module.log("train/max_angle_deg", angle)

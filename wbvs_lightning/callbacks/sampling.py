"""Hard-object sampling: training draws the objects that are learnt worst more often."""

import lightning as L
import numpy as np


class HardObjectSampling(L.Callback):
    """Set the training objects' odds from their per-pair loss, so that an object the model
    has not learnt gets more of each batch.

    Each object's loss ``L_o`` is an exponential moving average (``decay`` per step) of the
    module's logged ``<metric>/<object id>`` (``log_per_object``); every ``every_n_steps`` the
    odds become ``uniform_share / n + (1 - uniform_share) * L_o / sum(L)``, so no object's odds
    fall below ``uniform_share / n``. The odds reach the dataset at once with
    ``num_workers=0``; worker processes see them from the next epoch, when their copy of the
    dataset is made. The averages are saved in checkpoints, so a resumed run goes on with them.
    """

    def __init__(
        self,
        metric: str = "train/equi",
        uniform_share: float = 0.5,
        decay: float = 0.9,
        every_n_steps: int = 25,
    ) -> None:
        if not 0.0 <= uniform_share <= 1.0:
            raise ValueError(f"HardObjectSampling uniform_share={uniform_share} must lie in [0, 1]")
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"HardObjectSampling decay={decay} must lie in [0, 1)")
        if every_n_steps < 1:
            raise ValueError(f"HardObjectSampling every_n_steps={every_n_steps} must be >= 1")
        self.metric, self.uniform_share = metric, uniform_share
        self.decay, self.every_n_steps = decay, every_n_steps
        self.losses: dict[str, float] = {}

    def odds(self, object_ids: list[str]) -> np.ndarray:
        """The objects' odds from the current averages (uniform for objects not seen yet)."""
        count = len(object_ids)
        losses = np.array([self.losses.get(o, np.nan) for o in object_ids])
        if np.isnan(losses).all() or np.nansum(losses) <= 0:
            return np.full(count, 1.0 / count)
        losses = np.where(np.isnan(losses), np.nanmean(losses), losses)
        odds = self.uniform_share / count + (1 - self.uniform_share) * losses / losses.sum()
        return odds / odds.sum()

    def on_train_batch_end(self, trainer: L.Trainer, pl_module, outputs, batch, batch_idx) -> None:
        object_ids = trainer.datamodule.object_ids
        for object_id in object_ids:
            value = trainer.callback_metrics.get(f"{self.metric}/{object_id}")
            if value is None:
                continue
            value = float(value)
            previous = self.losses.get(object_id, value)
            self.losses[object_id] = self.decay * previous + (1 - self.decay) * value
        if trainer.global_step % self.every_n_steps == 0:
            odds = self.odds(object_ids)
            trainer.datamodule.dataset("train").object_weights = odds
            pl_module.log_dict(
                {f"train/odds/{o}": float(w) for o, w in zip(object_ids, odds, strict=True)}
            )

    def state_dict(self) -> dict:
        return {"losses": dict(self.losses)}

    def load_state_dict(self, state_dict: dict) -> None:
        self.losses = dict(state_dict.get("losses", {}))

    def on_train_start(self, trainer: L.Trainer, pl_module) -> None:
        if self.losses:  # resumed: go on with the restored odds
            odds = self.odds(trainer.datamodule.object_ids)
            trainer.datamodule.dataset("train").object_weights = odds

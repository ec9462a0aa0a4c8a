"""A callback that kills its process the way ``kill -9`` would (no cleanup, no exception)."""

import os

import lightning as L


class DieAtStep(L.Callback):
    """``os._exit`` at the start of training step ``step`` (after the checkpoints before it)."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            os._exit(137)

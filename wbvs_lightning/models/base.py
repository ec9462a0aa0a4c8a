"""What both LightningModules share: relative-pose validation metrics and the schedule."""

import math
from collections.abc import Callable
from dataclasses import asdict
from typing import Literal

import lightning as L
import torch
from lightning.pytorch.cli import OptimizerCallable
from torch import Tensor, nn

from ..geometry import quaternion_angle
from ..recipe import InputRecipe, PairConfig, RenderConfig

DEFAULT_RECIPE = InputRecipe.of(RenderConfig(), PairConfig())

BASELINE_BINS_DEG = [(0, 60), (60, 120), (120, 180)]


def checkpoint_recipe(checkpoint: dict) -> InputRecipe | None:
    """The input recipe a checkpoint's model was trained on: its own, or (a checkpoint saved
    before models kept one) that of its data's render and pair settings."""
    saved = checkpoint.get("hyper_parameters", {}).get("recipe")
    if saved is not None:
        return InputRecipe(**saved)
    data = checkpoint.get("datamodule_hyper_parameters", {})
    if "render" in data and "pair" in data:
        return InputRecipe.of(RenderConfig(**data["render"]), PairConfig(**data["pair"]))
    return None


class DivergenceError(FloatingPointError):
    """The training loss became NaN/inf or exploded."""


class RelativePoseModule(L.LightningModule):
    """Base for modules that estimate ``p`` for a pair; subclasses give ``training_step`` and
    ``predict_pose(batch) -> (B, 7)``. Validation and test log the geodesic rotation error of
    the estimate (degrees): median, mean, share under 15 deg, per baseline bin, per object, and
    the error of answering "identity" (the pairs' own rotation) for reference.

    Args:
        optimizer: optimiser class and its arguments (``class_path``/``init_args``).
        lr_schedule: linear warm-up over ``warmup_steps``, then constant or cosine to 0.
        cosine_fraction: with ``cosine``, the share of the steps after warm-up that the cosine
            spans, at the end; the rate is constant before it (1: cosine from the warm-up on;
            below 1: a warm-up / stable / decay schedule that keeps the rate high for longer).
        recipe: the input recipe of the images the model is trained on (linked from
            ``data.render`` and ``data.pair`` by the CLI; checked against the data and against
            a loaded checkpoint's).
        max_loss: a training loss above this (or NaN) stops the run.
        hold_pretrained_steps: for this many first steps the extractor's pretrained weights
            (``extractor.pretrained``: from a fit's checkpoint or ImageNet) are held fixed while
            the head (``h``, a regressor) and any new layer learn; then everything trains. A
            fresh head starts near the identity, so training through it at once would first
            teach the trunk to forget.
    """

    def __init__(
        self,
        optimizer: OptimizerCallable = torch.optim.AdamW,
        lr_schedule: Literal["constant", "cosine"] = "cosine",
        warmup_steps: int = 100,
        cosine_fraction: float = 1.0,
        recipe: InputRecipe = DEFAULT_RECIPE,
        max_loss: float = 1e4,
        hold_pretrained_steps: int = 0,
    ) -> None:
        super().__init__()
        if hold_pretrained_steps < 0:
            raise ValueError(f"model.hold_pretrained_steps={hold_pretrained_steps!r} must be >= 0")
        if lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"model.lr_schedule={lr_schedule!r} must be 'constant' or 'cosine'")
        if not 0 < cosine_fraction <= 1:
            raise ValueError(
                f"model.cosine_fraction={cosine_fraction!r} must lie in (0, 1] "
                "(1: a cosine from the warm-up on; 0.4: the rate held, then a cosine over the "
                "last 40 %)"
            )
        self.cosine_fraction = cosine_fraction
        self.optimizer_factory = optimizer
        self.lr_schedule = lr_schedule
        self.warmup_steps = warmup_steps
        self.recipe = InputRecipe(**recipe) if isinstance(recipe, dict) else recipe
        self.max_loss = max_loss
        self.hold_pretrained_steps = hold_pretrained_steps
        self._errors: dict[str, list[Tensor]] = {}

    # -- checks ------------------------------------------------------------------------------
    @property
    def centred(self) -> bool:
        return self.recipe.centering

    def save_recipe(self) -> None:
        """Keep the recipe in the hyperparameters as a plain dict (a checkpoint then loads with
        ``weights_only``); subclasses call it after ``save_hyperparameters``."""
        self.hparams["recipe"] = asdict(self.recipe)

    def setup(self, stage: str) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is not None:
            self.recipe.check(datamodule.recipe, "this run's data", "the model")

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """Refuse weights trained on other images than this model's recipe."""
        saved = checkpoint_recipe(checkpoint)
        if saved is not None:
            saved.check(self.recipe, "this run's data")

    def on_fit_start(self) -> None:
        # checked here, not when built, so that a sweep's points build without a checkpoint
        if self.hold_pretrained_steps and not self.extractor.pretrained:
            raise ValueError(
                f"model.hold_pretrained_steps={self.hold_pretrained_steps} holds the "
                "extractor's pretrained weights, but it has none: set "
                "model.init_args.extractor.init_args.weights (a fit's best.ckpt, e.g. the main "
                "job's), or hold_pretrained_steps=0"
            )

    def on_train_batch_start(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        if self.extractor.pretrained:
            self.extractor.hold_pretrained(self.global_step < self.hold_pretrained_steps)

    def check_loss(self, loss: Tensor) -> None:
        if not torch.isfinite(loss) or loss.item() > self.max_loss:
            saved = {
                path
                for callback in self.trainer.checkpoint_callbacks
                for path in (callback.best_model_path, callback.last_model_path)
                if path
            }
            last = ", ".join(sorted(saved)) or "none yet"
            raise DivergenceError(
                f"training loss is {loss.item():.4g} at step {self.global_step} (epoch "
                f"{self.current_epoch}); stopped. Last good checkpoint: {last}. Lower the "
                "learning rate (model.optimizer.init_args.lr) or raise the warm-up."
            )

    # -- evaluation --------------------------------------------------------------------------
    def predict_pose(self, batch: dict[str, Tensor]) -> Tensor:
        raise NotImplementedError

    def _evaluate(
        self, batch: dict[str, Tensor], prefix: str, estimate: Tensor | None = None
    ) -> None:
        """Store the rotation errors of ``estimate`` (default ``predict_pose(batch)``)."""
        estimate = self.predict_pose(batch) if estimate is None else estimate
        error = torch.rad2deg(quaternion_angle(estimate[:, 3:], batch["pose"][:, 3:]))
        store = self._errors.setdefault(prefix, [])
        columns = [error, torch.rad2deg(batch["angle"]), batch["object_index"].to(error)]
        store.append(torch.stack(columns, -1))

    def _gather_rows(self, local: Tensor) -> Tensor:
        """Every rank's ``(n_rank, 3)`` rows, also where the ranks hold different counts (the
        val pairs need not divide by the number of ranks): padded for the gather, then cut."""
        counts = self.all_gather(torch.tensor([len(local)], device=local.device)).reshape(-1)
        largest = int(counts.max())
        padding = local.new_full((largest - len(local), local.shape[1]), float("nan"))
        gathered = self.all_gather(torch.cat([local, padding])).reshape(-1, largest, 3)
        parts = zip(gathered, counts.tolist(), strict=True)
        return torch.cat([rows[:count] for rows, count in parts])

    def _log_errors(self, prefix: str) -> None:
        rows = self._errors.pop(prefix, [])
        if not rows:
            return
        table = self._gather_rows(torch.cat(rows))
        error, baseline, objects = table[:, 0], table[:, 1], table[:, 2].long()
        metrics = {
            f"{prefix}/rot_err_median": error.median(),
            f"{prefix}/rot_err_mean": error.mean(),
            f"{prefix}/rot_acc_15deg": (error < 15).float().mean(),
            f"{prefix}/identity_err_median": baseline.median(),
            f"{prefix}/identity_err_mean": baseline.mean(),
        }
        for low, high in BASELINE_BINS_DEG:
            inside = (baseline >= low) & (baseline < high)
            if inside.any():
                metrics[f"{prefix}/rot_err_median_{low}_{high}"] = error[inside].median()
        for index in objects.unique().tolist():
            metrics[f"{prefix}/rot_err_median/{self.object_name(index)}"] = error[
                objects == index
            ].median()
        self.log_dict(metrics, sync_dist=False, rank_zero_only=True)

    def object_names(self) -> list[str]:
        datamodule = getattr(self._trainer, "datamodule", None) if self._trainer else None
        return list(getattr(datamodule, "object_ids", []))

    def object_name(self, index: int) -> str:
        names = self.object_names()
        return names[index] if index < len(names) else f"object_{index}"

    def log_per_object(self, key: str, values: Tensor, objects: Tensor) -> None:
        """Log the mean of ``values`` ``(N,)`` over each object of ``objects`` ``(N,)`` that
        the batch holds, as ``<key>/<object id>`` (e.g. for ``HardObjectSampling``); an epoch's
        value weighs each batch by its count of that object."""
        for index in objects.unique().tolist():
            chosen = objects == index
            self.log(
                f"{key}/{self.object_name(index)}",
                values[chosen].mean(),
                batch_size=int(chosen.sum()),
            )

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def on_validation_epoch_end(self) -> None:
        self._log_errors("val")

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def on_test_epoch_end(self) -> None:
        self._log_errors("test")

    def predict_step(self, batch: dict[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        return {
            "pose": self.predict_pose(batch),
            "target": batch["pose"],
            "object_index": batch["object_index"],
        }

    # -- optimisation ------------------------------------------------------------------------
    def configure_optimizers(self):
        return warmup_schedule(
            self.optimizer_factory(self.parameters()),
            self.trainer,
            self.lr_schedule,
            self.warmup_steps,
            self.cosine_fraction,
        )


def warmup_schedule(
    optimizer: torch.optim.Optimizer,
    trainer: L.Trainer,
    lr_schedule: str,
    warmup_steps: int,
    cosine_fraction: float = 1.0,
):
    """Lightning's ``configure_optimizers`` answer: a linear warm-up over ``warmup_steps``,
    then the rate held (``constant``) or a cosine to 0 over the last ``cosine_fraction`` of the
    steps after the warm-up (``cosine``), stepped every optimiser step."""
    if lr_schedule == "constant" and warmup_steps == 0:
        return optimizer
    total = max(1, int(trainer.estimated_stepping_batches))
    warmup = min(warmup_steps, total // 2)
    cosine = lr_schedule == "cosine"
    decay = max(1, round(cosine_fraction * (total - warmup)))

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        if not cosine or step < total - decay:
            return 1.0
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - (total - decay)) / decay)))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


class RegressionModule(RelativePoseModule):
    """A supervised baseline: the trunk ``extractor`` and a head ``regressor`` built for its
    feature size, trained on pose labels with ``translation_weight`` on the translation term;
    ``**kwargs`` go to ``RelativePoseModule``."""

    def __init__(
        self,
        extractor: nn.Module,
        regressor: Callable[[int], nn.Module],
        translation_weight: float = 1.0,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.save_hyperparameters(ignore=["extractor", "regressor", "optimizer"])
        self.save_recipe()
        self.extractor = extractor
        self.regressor = regressor(extractor.feature_dim)
        self.translation_weight = translation_weight

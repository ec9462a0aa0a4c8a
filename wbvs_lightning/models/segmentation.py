"""The segmenter's LightningModule: cross-entropy + Dice, IoU per object in validation."""

from collections.abc import Callable
from typing import Literal

import lightning as L
import torch
from lightning.pytorch.cli import OptimizerCallable
from torch import Tensor, nn
from torch.nn import functional as F

from ..recipe import DEFAULT_OBJECTS
from .base import DivergenceError, warmup_schedule


def dice_loss(logits: Tensor, labels: Tensor, per_image: bool = False) -> Tensor:
    """``1 - `` the soft Dice coefficient, averaged over the classes present in the labels:
    ``logits`` ``(B, C, H, W)``, ``labels`` ``(B, H, W)``. Over the batch's pixels, or with
    ``per_image`` image by image (then a small, far object's outline weighs as much as a near
    one's)."""
    probabilities = logits.softmax(1)
    one_hot = F.one_hot(labels, logits.shape[1]).permute(0, 3, 1, 2).to(probabilities)
    axes = (2, 3) if per_image else (0, 2, 3)
    intersection = (probabilities * one_hot).sum(axes)
    total = probabilities.sum(axes) + one_hot.sum(axes)
    present = one_hot.sum(axes) > 0
    dice = (2 * intersection + 1) / (total + 1)
    return 1 - dice[present].mean()


def confusion_counts(predicted: Tensor, labels: Tensor, classes: int) -> Tensor:
    """``(classes, 3)`` pixel counts of intersection, prediction and label per class."""
    predicted, labels = predicted.reshape(-1), labels.reshape(-1)
    intersection = torch.bincount(labels[predicted == labels], minlength=classes)
    return torch.stack(
        [
            intersection,
            torch.bincount(predicted, minlength=classes),
            torch.bincount(labels, minlength=classes),
        ],
        -1,
    )


class SegmentationModule(L.LightningModule):
    """Trains a segmenter of ``objects`` (class ``i + 1``; 0 the background) on the labelled
    cluttered renders of ``SegmentationDataModule``.

    Args:
        net: a class (or factory) of the segmenter taking ``num_classes``
            (``len(objects) + 1``); built here so net and classes always agree.
        objects: the object ids of the classes (linked from ``data.objects`` by the CLI; the
            servo loop checks them against its pose model's).
        image_size: the input's longer side the net was trained at (linked from
            ``data.image_size``; inference reduces images to it).
        dice_weight: weight of the Dice loss beside the cross-entropy.
        dice_per_image: the Dice loss image by image instead of over the batch's pixels.
        max_loss: a training loss above this (or NaN) stops the run.

    Validation logs ``val/miou`` (the mean IoU over the objects, background excluded),
    ``val/iou/<object>``, ``val/iou/background`` and ``val/loss``; IoU is the dataset's
    intersection over union, summed over the split's pixels.
    """

    def __init__(
        self,
        net: Callable[[int], nn.Module],
        objects: list[str] = DEFAULT_OBJECTS,
        image_size: int = 128,
        dice_weight: float = 1.0,
        dice_per_image: bool = False,
        optimizer: OptimizerCallable = torch.optim.AdamW,
        lr_schedule: Literal["constant", "cosine"] = "cosine",
        warmup_steps: int = 100,
        max_loss: float = 1e3,
    ) -> None:
        super().__init__()
        if dice_weight < 0:
            raise ValueError(f"model.dice_weight={dice_weight!r} must be >= 0")
        if lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"model.lr_schedule={lr_schedule!r} must be 'constant' or 'cosine'")
        if not objects:
            raise ValueError("model.objects is empty: the segmenter needs at least one object")
        self.save_hyperparameters(ignore=["net", "optimizer"])
        self.objects = list(objects)
        self.image_size = image_size
        self.net = net(len(self.objects) + 1)
        self.dice_weight, self.dice_per_image = dice_weight, dice_per_image
        self.optimizer_factory = optimizer
        self.lr_schedule = lr_schedule
        self.warmup_steps = warmup_steps
        self.max_loss = max_loss
        self._counts: Tensor | None = None

    @property
    def num_classes(self) -> int:
        return len(self.objects) + 1

    def forward(self, images: Tensor) -> Tensor:
        return self.net(images)

    def loss(self, logits: Tensor, labels: Tensor) -> Tensor:
        dice = dice_loss(logits, labels, self.dice_per_image)
        return F.cross_entropy(logits, labels) + self.dice_weight * dice

    def setup(self, stage: str) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        ids = getattr(datamodule, "object_ids", None)
        if ids is not None and list(ids) != self.objects:
            raise ValueError(
                f"model.objects={self.objects} but the data labels {ids}: link them (the CLI "
                "does) or give the same list"
            )

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss = self.loss(self(batch["image"]), batch["labels"])
        if not torch.isfinite(loss) or loss.item() > self.max_loss:
            raise DivergenceError(
                f"training loss is {loss.item():.4g} at step {self.global_step}; stopped. Lower "
                "the learning rate (model.optimizer.init_args.lr) or raise the warm-up."
            )
        self.log("train/loss", loss, prog_bar=True)
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        logits = self(batch["image"])
        self.log("val/loss", self.loss(logits, batch["labels"]), batch_size=len(logits))
        counts = confusion_counts(logits.argmax(1), batch["labels"], self.num_classes)
        self._counts = counts if self._counts is None else self._counts + counts

    def on_validation_epoch_end(self) -> None:
        if self._counts is None:
            return
        counts = self.all_gather(self._counts)
        counts = counts.reshape(-1, self.num_classes, 3).sum(0).double()
        self._counts = None
        union = counts[:, 1] + counts[:, 2] - counts[:, 0]
        iou = counts[:, 0] / union.clamp(min=1)
        metrics = {"val/miou": iou[1:].mean(), "val/iou/background": iou[0]}
        metrics |= {f"val/iou/{name}": iou[i + 1] for i, name in enumerate(self.objects)}
        self.log_dict({key: value.float() for key, value in metrics.items()})

    def configure_optimizers(self):
        optimizer = self.optimizer_factory(self.parameters())
        return warmup_schedule(optimizer, self.trainer, self.lr_schedule, self.warmup_steps)

import pytest
import torch
from torch.nn import functional as F

from wbvs_lightning.models.segmentation import SegmentationModule, confusion_counts, dice_loss
from wbvs_lightning.nets import Segmenter


def one_hot_logits(labels: torch.Tensor, classes: int, scale: float = 20.0) -> torch.Tensor:
    return scale * F.one_hot(labels, classes).permute(0, 3, 1, 2).float()


def test_dice_is_zero_for_a_perfect_answer_and_near_one_for_a_wrong_one():
    labels = torch.zeros(2, 8, 8, dtype=torch.long)
    labels[:, 2:5, 2:6] = 1
    labels[1, 6:, 6:] = 2
    assert dice_loss(one_hot_logits(labels, 3), labels) == pytest.approx(0.0, abs=1e-3)
    wrong = (labels + 1) % 3
    assert dice_loss(one_hot_logits(wrong, 3), labels) > 0.95


def test_dice_per_image_weighs_a_small_object_as_much_as_a_large_one():
    """Image 0 shows class 1 large (144 px) and right, image 1 shows it small (16 px) and
    missed: over the batch's pixels the large one hides the miss, image by image the miss is
    one of the four (image, class) Dice terms."""
    labels = torch.zeros(2, 16, 16, dtype=torch.long)
    labels[0, :12, :12] = 1
    labels[1, :4, :4] = 1
    predicted = labels.clone()
    predicted[1] = 0
    logits = one_hot_logits(predicted, 2)
    assert dice_loss(logits, labels) < 0.05
    assert dice_loss(logits, labels, per_image=True) == pytest.approx(0.24, abs=0.02)


def test_confusion_counts_give_the_iou_of_known_masks():
    labels = torch.tensor([[0, 0, 1, 1], [0, 2, 2, 1]])
    predicted = torch.tensor([[0, 1, 1, 1], [0, 2, 0, 1]])
    counts = confusion_counts(predicted, labels, 3)
    # class 1: label 3 px, predicted 4, both 3 -> IoU 3 / 4; class 2: 1 of 2 -> 1 / 2
    torch.testing.assert_close(counts[1], torch.tensor([3, 4, 3]))
    torch.testing.assert_close(counts[2], torch.tensor([1, 1, 2]))
    union = counts[:, 1] + counts[:, 2] - counts[:, 0]
    assert (counts[1:, 0] / union[1:]).tolist() == [0.75, 0.5]


def test_the_module_builds_its_net_for_its_objects_and_refuses_bad_values():
    module = SegmentationModule(lambda classes: Segmenter(classes, channels=(4, 8)), ["a", "b"])
    assert module.num_classes == 3 and module(torch.rand(1, 3, 16, 16)).shape == (1, 3, 16, 16)
    with pytest.raises(ValueError, match="dice_weight=-1"):
        SegmentationModule(lambda classes: Segmenter(classes), ["a"], dice_weight=-1)
    with pytest.raises(ValueError, match="objects is empty"):
        SegmentationModule(lambda classes: Segmenter(classes), [])

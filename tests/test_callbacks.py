import math

import pytest

from tests.test_cli import MAIN, TINY, run_args
from wbvs_lightning.callbacks import BaselineCurriculum
from wbvs_lightning.cli import lightning_cli


def test_schedule_values():
    curriculum = BaselineCurriculum(start_deg=30, end_deg=180, ramp_fraction=0.5)
    assert curriculum.max_angle(0, 100) == 30
    assert curriculum.max_angle(25, 100) == pytest.approx(105)
    assert curriculum.max_angle(80, 100) == 180
    with pytest.raises(ValueError, match="start_deg"):
        BaselineCurriculum(start_deg=0)


def test_curriculum_restricts_the_training_pairs(tmp_path):
    cli = lightning_cli(
        [
            "fit",
            "-c",
            MAIN,
            "-c",
            TINY,
            *run_args(tmp_path),
            "--data.pair.centering=false",
            "--model.init_args.transformer.init_args.free_centroid=true",
            "--data.mode=online",
            "--data.precompute_views=false",
            "--trainer.callbacks+=wbvs_lightning.callbacks.BaselineCurriculum",
            "--trainer.callbacks.start_deg=20",
            "--trainer.callbacks.end_deg=20",
            "--trainer.callbacks.every_n_steps=1",
        ]
    )
    train = cli.datamodule.dataset("train")
    assert train.pair.max_angle_deg == 20
    angles = [math.degrees(float(train[i]["angle"])) for i in range(6)]
    assert max(angles) <= 20
    val_angles = [math.degrees(float(p["angle"])) for p in cli.datamodule.dataset("val")]
    assert max(val_angles) > 20  # validation keeps its wide pairs

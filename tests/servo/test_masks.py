"""The servo loop on a segmenter's masks instead of the simulator's."""

import json

import numpy as np
import pytest

from tests.servo.conftest import SCENE
from tests.test_masks import predictor_of
from wbvs_lightning.experiments.reports.servo import read_results
from wbvs_lightning.experiments.servo_run import default_out, run_benchmark
from wbvs_lightning.masks import SUPPORT_TOLERANCE_M
from wbvs_lightning.servo.controllers import OracleController
from wbvs_lightning.servo.episodes import load_episodes
from wbvs_lightning.servo.loop import LoopConfig, PredictedMasks, run_episode
from wbvs_lightning.sim.robot import PandaScene

BOX = np.zeros((64, 64), np.uint8)
BOX[20:40, 24:44] = 1  # the segmenter's answer for every image: label 1 ("box") there


class Recording(OracleController):
    def reset(self):
        self.seen = []

    def command(self, current, target):
        self.seen.append((current, target))
        return super().command(current, target)


def run(base_file, assets, kinematics, masks, controller):
    episode = load_episodes(base_file, None)[0][0]
    episode.object_id = "box"  # the fake segmenter's name for the cracker box
    scene = PandaScene(assets[0], SCENE)
    return run_episode(episode, assets[0], scene, kinematics, controller, LoopConfig(), masks)


@pytest.mark.parametrize("keep_target", [False, True])
def test_the_controller_sees_the_segmenters_masks(base_file, assets, kinematics, keep_target):
    controller = Recording()
    predictor = predictor_of(BOX)
    masks = PredictedMasks(predictor, keep_target=keep_target)
    result = run(base_file, assets, kinematics, masks, controller)
    assert controller.seen and result.strict_success
    sizes = []
    for current, target in controller.seen:
        # the segmenter's box, less what the look's depth puts on the table
        predicted = predictor.mask(current.rgb, "box", current.depth)
        np.testing.assert_array_equal(current.mask, predicted)
        assert predicted.any() and not predicted[BOX == 0].any()
        sizes.append(predicted.sum())
        expected = predictor.mask(target.rgb, "box", target.depth)
        assert np.array_equal(target.mask, expected) != keep_target  # kept: the simulator's
    assert min(sizes) < (BOX == 1).sum()  # the depth was used
    assert result.segment_ms > 0


def test_an_object_the_segmenter_finds_nowhere_is_lost_without_a_move(
    base_file, assets, kinematics
):
    class Learned(OracleController):
        """Acts only where it sees the object, as every controller but the oracle."""

        def command(self, current, target):
            return super().command(current, target) if current.mask.any() else None

    nothing = PredictedMasks(predictor_of(np.zeros((64, 64), np.uint8)))
    result = run(base_file, assets, kinematics, nothing, Learned())
    assert result.status == "lost_object" and set(result.stages) == {"H"}
    assert len(set(np.round(result.step_adds, 9))) == 1  # the arm never moved


def test_mask_sources_are_checked():
    assert PredictedMasks.of("simulator", None) is None
    with pytest.raises(ValueError, match="needs --segmenter"):
        PredictedMasks.of("predicted", None)
    with pytest.raises(ValueError, match="masks='drawn'"):
        PredictedMasks.of("drawn", None)
    with pytest.raises(ValueError, match="add --masks predicted"):
        PredictedMasks.of("simulator", "segmenter.ckpt")


def test_a_benchmark_on_predicted_masks_records_its_segmenter(
    base_file, segmenter_checkpoint, tmp_path
):
    out = tmp_path / "features"

    def predicted(**options) -> dict:
        return run_benchmark(
            "features",
            base_file,
            out,
            progress=False,
            masks="predicted",
            segmenter=segmenter_checkpoint,
            **options,
        )

    summary = predicted()
    identity = json.loads((out / "identity.json").read_text())
    assert identity["masks"] == "predicted" and len(identity["segmenter_sha256"]) == 64
    assert identity["support_tolerance_m"] == SUPPORT_TOLERANCE_M
    rows = read_results(out / "episodes.csv")
    assert len(rows) == 2 and all(row["segment_ms"] > 0 for row in rows)
    assert summary["overall"]["segment_ms"] > 0
    with pytest.raises(ValueError, match="holds another run"):  # not the simulator's masks
        run_benchmark("features", base_file, out, progress=False)
    with pytest.raises(ValueError, match="holds another run"):  # the support surface kept
        predicted(support_tolerance_m=None)
    assert default_out("features", "ycb6.json", masks="predicted").name == "features_ycb6_predicted"
    assert default_out("features", "ycb6.json").name == "features_ycb6"

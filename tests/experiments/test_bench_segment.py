import json

import pytest

from tests.servo.conftest import SCENE
from wbvs_lightning.cli import main
from wbvs_lightning.servo.episodes import save_episodes
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.sim.kinematics import PandaKinematics


def test_bench_segment_prints_iou_per_object_and_time_per_mask(
    segmenter_checkpoint, tmp_path, capsys
):
    out = tmp_path / "segment.json"
    main(
        [
            "bench-segment",
            "--segmenter",
            str(segmenter_checkpoint),
            "--images",
            "4",
            "--clutter.image_size",
            "64",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert "003_cracker_box" in printed and "ms per mask" in printed
    figures = json.loads(out.read_text())
    assert set(figures["iou"]) == {"003_cracker_box", "009_gelatin_box"}
    assert all(0 <= v <= 1 for v in figures["iou"].values()) and figures["ms_per_mask"] > 0
    assert figures["images"] == 4 and figures["image_size"] == 64
    assert "miou_image_alone" not in figures  # the cluttered renders come without depth


def test_bench_segment_scores_an_episodes_files_images_in_either_world(
    segmenter_checkpoint, tmp_path, assets, capsys
):
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 2, SCENE, PandaKinematics()
    )
    path = tmp_path / "two.json"
    save_episodes(path, episodes, SCENE)
    arguments = ["bench-segment", "--segmenter", str(segmenter_checkpoint)]
    for world in ("sapien", "mitsuba"):
        out = tmp_path / f"{world}.json"
        main([*arguments, "--episodes", str(path), "--world", world, "--out", str(out)])
        figures = json.loads(out.read_text())
        assert set(figures["iou"]) == {"003_cracker_box"}  # the file's object alone
        assert 0 <= figures["miou"] <= 1 and figures["images"] == 4  # targets and starts
        assert figures["image_size"] == SCENE.image_size
        assert set(figures["iou_image_alone"]) == {"003_cracker_box"}  # and without depth
    printed = capsys.readouterr().out
    assert "4 images at 64 px" in printed and "IoU, image alone" in printed
    with pytest.raises(SystemExit):
        main([*arguments, "--world", "mitsuba"])  # it renders an episodes file's images

import json

from wbvs_lightning.cli import main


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

import pandas as pd
import pytest

from tests.test_cli import fit
from wbvs_lightning.cli import main


def test_bench_elevation_scores_each_object_and_band_with_seeded_pairs(tmp_path, capsys):
    checkpoint = fit(tmp_path / "fit") / "checkpoints" / "last.ckpt"
    arguments = ["bench-elevation", "--ckpt", str(checkpoint), "--objects", "003_cracker_box"]
    arguments += ["--bands_deg", "[[20, 40], [70, 88]]", "--pairs", "2", "--image_size", "64"]
    main([*arguments, "--out", str(tmp_path / "a.csv")])
    printed = capsys.readouterr().out
    assert "003_cracker_box" in printed and "20-40" in printed and "70-88" in printed
    errors = pd.read_csv(tmp_path / "a.csv")
    assert errors.groupby("band").size().to_dict() == {"20-40": 2, "70-88": 2}
    assert errors["rotation_deg"].between(0, 180).all()
    main([*arguments, "--out", str(tmp_path / "b.csv")])
    pd.testing.assert_frame_equal(errors, pd.read_csv(tmp_path / "b.csv"))  # seeded
    with pytest.raises(SystemExit):
        main([*arguments[:-2], "--pairs", "0"])
    with pytest.raises(SystemExit):
        main([*arguments[:6], "--bands_deg", "[[40, 20]]"])

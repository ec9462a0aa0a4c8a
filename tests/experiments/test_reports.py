import csv
import math
import os

import pytest

from wbvs_lightning.experiments.reports.training import training_summary, write_summary

HEADER = ["step", "train/loss", "val/rot_err_median", "val/rot_err_mean", "val/rot_err_median/can"]


def make_run(root, name, rows, seconds):
    run = root / name / "version_0"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("seed_everything: 0\n")
    with open(run / "metrics.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(HEADER)
        writer.writerows(rows)
    start = (run / "config.yaml").stat().st_mtime
    os.utime(run / "metrics.csv", (start + seconds, start + seconds))


def test_training_summary_reads_start_end_best_wall_time_and_objects(tmp_path):
    make_run(tmp_path, "init_a", [[0, "", 120.0, 118.0, 130.0]], 5)
    rows = [[9, 1.0, "", "", ""], [199, "", 40.0, 50.0, 70.0], [399, "", 45.0, 52.0, 60.0]]
    make_run(tmp_path, "a", rows, 600)
    (row,) = training_summary(tmp_path, ["a"])
    assert row["start_rot_err_median"] == 120.0
    assert (row["steps"], row["end_rot_err_median"], row["end_rot_err_mean"]) == (400, 45.0, 52.0)
    assert (row["best_step"], row["best_rot_err_median"]) == (200, 40.0)
    assert row["end_rot_err_median/can"] == 60.0
    assert row["wall_min"] == pytest.approx(10.0)
    write_summary([row], tmp_path / "out")
    text = (tmp_path / "out" / "summary.md").read_text()
    table = [" ".join(line.split()) for line in text.splitlines()]  # without the padding
    assert table[0].startswith("| run | steps |") and "wall min" in table[0]
    assert table[2].startswith("| a | 400 | 120.0 | 45.0 | 52.0 |")
    assert table[2].endswith("| 10.0 |")


def test_a_run_without_an_init_run_is_summarised_with_no_start(tmp_path):
    make_run(tmp_path, "b", [[199, "", 40.0, 50.0, 70.0]], 60)
    (row,) = training_summary(tmp_path, ["b"])
    assert math.isnan(row["start_rot_err_median"]) and row["end_rot_err_median"] == 40.0


def test_results_dir_names_a_wrong_wbvs_results(tmp_path, monkeypatch):
    from wbvs_lightning.experiments.reports import results_dir

    monkeypatch.setenv("WBVS_RESULTS", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="WBVS_RESULTS=.*nowhere is not a folder"):
        results_dir()
    monkeypatch.setenv("WBVS_RESULTS", str(tmp_path))
    assert results_dir() == tmp_path


def test_an_arm_pools_the_finished_seeds_of_its_points(tmp_path):
    from wbvs_lightning.experiments.reports import arm_summary

    index = tmp_path / "lambda.csv"
    header = "point,status,lambda_geo,seed_everything,rot_err_median,best_rot_err_median,step"
    rows = ["a,finished,1.0,0,24.0,23.0,2500", "b,finished,1.0,1,26.0,25.0,2500"]
    rows += ["c,failed,1.0,2,,,", "d,finished,0.0,0,19.0,19.0,2500"]
    index.write_text("\n".join([header, *rows]) + "\n")
    arm = arm_summary(index, {"lambda_geo": 1.0})
    assert (arm["seeds"], arm["steps"], arm["rot_err_median mean"]) == (2, 2500, 25.0)
    assert arm["rot_err_median std"] == pytest.approx(1.4)
    assert arm["best_rot_err_median mean"] == 24.0 and math.isnan(arm["feature_std mean"])
    assert arm_summary(index)["seeds"] == 3
    with pytest.raises(KeyError, match="no column 'lambda'"):
        arm_summary(index, {"lambda": 1.0})

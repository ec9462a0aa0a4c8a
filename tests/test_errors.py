"""Bad inputs a user can make: each is one line ``error: ...`` on stderr and exit status 2,
before any long work; ``--debug`` keeps the traceback."""

from pathlib import Path

import pytest
import torch

from wbvs_lightning.cli import main

ROOT = Path(__file__).resolve().parents[1]
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")


def fit(*extra: str) -> list[str]:
    return ["fit", "-c", MAIN, "-c", TINY, *extra]


def files(tmp_path: Path) -> dict[str, Path]:
    """Bad files, made fresh for each case."""
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    not_json = tmp_path / "episodes.json"
    not_json.write_text("{ not json")
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "epoch": 3}, foreign)
    return {"empty": empty, "not_json": not_json, "foreign": foreign}


CASES = {
    "missing config": (["fit", "-c", "sweeps/nowhere.yaml"], "does not exist"),
    "unknown key": (fit("--data.no_such_key=1"), "no_such_key"),
    "wrong type": (fit("--data.render.image_size=abc"), "image_size"),
    "image size too small": (fit("--data.render.image_size=8"), "image_size"),
    "batch size 0": (fit("--data.batch_size=0"), "data.batch_size=0 must be at least 1"),
    "object size out of range": (fit("--data.pair.object_size=2"), "object_size=2"),
    "angles reversed": (fit("--data.pair.min_angle_deg=90", "--data.pair.max_angle_deg=30"), "min"),
    "lambda below 0": (fit("--model.init_args.lambda_geo=-1"), "lambda_geo=-1"),
    "feature_dim not a multiple of 3": (
        fit("--model.init_args.extractor.init_args.feature_dim=10"),
        "multiple of 3",
    ),
    "unknown backbone": (fit("--model.init_args.extractor.init_args.backbone=vgg"), "vgg"),
    "unknown object": (fit("--data.objects=[999_foo]"), "999_foo"),
    "missing asset folder": (fit("--data.asset_root=/nowhere"), "/nowhere"),
    "servo without a checkpoint": (["servo", "--controller", "ours"], "needs --ckpt"),
    "servo missing checkpoint": (
        ["servo", "--controller", "ours", "--ckpt", "/nowhere.ckpt"],
        "not found",
    ),
    "servo foreign checkpoint": (
        ["servo", "--controller", "ours", "--ckpt", "{foreign}"],
        "not a checkpoint of a wbvs_lightning fit run",
    ),
    "episodes not JSON": (
        ["servo", "--controller", "oracle", "--episodes", "{not_json}"],
        "is not JSON",
    ),
    "empty sweep file": (["sweep", "{empty}"], "sweep"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    argv, expected = CASES[case]
    paths = files(tmp_path)
    argv = [arg.format(**paths) for arg in argv]
    if argv[0] == "fit":
        argv += [f"--data.cache_dir={tmp_path / 'cache'}", f"--trainer.default_root_dir={tmp_path}"]
    if argv[0] == "servo":
        argv += ["--out", str(tmp_path / "servo")]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_info.value.code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert expected in lines[0]


def test_debug_keeps_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="must be at least 1"):
        main(fit("--data.batch_size=0", f"--data.cache_dir={tmp_path}", "--debug"))

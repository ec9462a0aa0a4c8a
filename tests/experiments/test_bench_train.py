"""bench-train's side-by-side variants: the file format, the commands, one real comparison."""

from pathlib import Path

import pytest
import yaml

from wbvs_lightning.cli import lightning_cli, main
from wbvs_lightning.experiments.bench_train import BenchmarkError, load_variants, variant_command

ROOT = Path(__file__).resolve().parents[2]
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")
SHIPPED = sorted((ROOT / "sweeps" / "bench").glob("*.yaml"))


@pytest.mark.parametrize(
    ("path", "label"), [(path, label) for path in SHIPPED for label in load_variants(path)]
)
def test_every_shipped_variant_instantiates(path, label, tmp_path):
    overrides = load_variants(path)[label].get("overrides", [])
    cli = lightning_cli(["-c", MAIN, f"--data.cache_dir={tmp_path}", *overrides], run=False)
    assert cli.model.recipe == cli.datamodule.recipe


def test_bad_variants_files_name_the_problem(tmp_path):
    path = tmp_path / "variants.yaml"
    path.write_text(yaml.safe_dump({"fast": {"overides": []}}))
    with pytest.raises(BenchmarkError, match="unknown keys \\['overides'\\]"):
        load_variants(path)
    path.write_text("[]")
    with pytest.raises(BenchmarkError, match="label"):
        load_variants(path)
    with pytest.raises(BenchmarkError, match="cannot read"):
        load_variants(tmp_path / "missing.yaml")


def test_too_short_an_epoch_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["bench-train", "--", "-c", MAIN, "-c", TINY, f"--data.cache_dir={tmp_path}"])
    assert exit_info.value.code == 2
    assert "fewer than the 3 warm-up + 20 measured steps" in capsys.readouterr().err


def test_variant_command_carries_threads_and_overrides(tmp_path):
    spec = {"overrides": ["--data.batch_size=8"], "threads": 1, "interop_threads": 1}
    command = variant_command(spec, ["-c", MAIN], 5, tmp_path / "out.json")
    assert command[4:] == [
        "--steps=5",
        f"--json_out={tmp_path / 'out.json'}",
        "--threads=1",
        "--interop_threads=1",
        "--",
        "-c",
        MAIN,
        "--data.batch_size=8",
    ]


def test_two_variants_are_measured_in_one_table(tmp_path, capsys):
    path = tmp_path / "variants.yaml"
    path.write_text(
        yaml.safe_dump({"as configured": {}, "one thread": {"threads": 1}}, sort_keys=False)
    )
    main(
        ["bench-train", "--variants", str(path), "--steps", "2", "--", "-c", MAIN, "-c", TINY]
        + [f"--data.cache_dir={tmp_path / 'cache'}", "--data.train_pairs=32"]
    )
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("|")]
    header, _, first, second = lines
    assert "model_only pairs/s" in header and "model x first" in header
    assert first.split("|")[1].strip() == "as configured"
    assert second.split("|")[3].strip().startswith("1/")  # its process ran on one thread
    assert float(first.split("|")[-2]) == pytest.approx(1.0)

"""The sweep launcher: file checks, grid expansion, every generated command line parses, a real
tiny sweep with a crashing point, skipping, resuming, and the wandb export."""

import itertools
import json
from pathlib import Path

import pytest
import yaml

from wbvs_lightning.cli import main
from wbvs_lightning.experiments.lightning import ParseOnlyCLI
from wbvs_lightning.experiments.sweep import (
    SweepError,
    check_command_lines,
    load_sweep,
    run_sweep,
    wandb_definition,
)

ROOT = Path(__file__).resolve().parents[2]
SWEEP_FILES = sorted(
    p for p in (ROOT / "sweeps").glob("*.yaml") if "sweep" in yaml.safe_load(p.read_text())
)
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")


def write_sweep(tmp_path: Path, spec: dict, name: str = "my_sweep") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"sweep": spec}))
    return path


def test_the_ablation_sweeps_exist_with_seeds():
    names = {p.stem for p in SWEEP_FILES}
    assert {"lambda", "feature_dim", "transformer", "rpr", "no_centering"} <= names
    for path in SWEEP_FILES:
        sweep = load_sweep(path)
        assert len(sweep.grid["seed_everything"]) >= 2, path.name
        assert f"python -m wbvs_lightning sweep sweeps/{path.name}" in path.read_text()


def test_grid_expands_in_order_and_set_replaces_or_adds(tmp_path):
    path = write_sweep(
        tmp_path,
        {
            "configs": [MAIN],
            "grid": {"model.init_args.lambda_geo": [0.0, 1.0], "seed_everything": [0, 1, 2]},
        },
    )
    sweep = load_sweep(path)
    assert sweep.name == "my_sweep"
    points = sweep.points()
    assert len(points) == 6 and points[1].values == {
        "model.init_args.lambda_geo": 0.0,
        "seed_everything": 1,
    }
    assert points[1].name == "lambda_geo-0.0_seed_everything-1"
    assert sweep.fit_args(points[1]) == [
        "-c",
        MAIN,
        "--model.init_args.lambda_geo=0.0",
        "--seed_everything=1",
    ]
    clash = write_sweep(
        tmp_path,
        {"configs": [MAIN], "grid": {"a.lr": [1], "b.lr": [2], "data.objects": [["x", "y"]]}},
        "clash",
    )
    assert load_sweep(clash).points()[0].name == "a.lr-1_b.lr-2_objects-__x____y__"
    narrowed = load_sweep(path, [TINY], ["seed_everything=0", "trainer.max_steps=5"])
    assert [p.values["seed_everything"] for p in narrowed.points()] == [0, 0]
    args = narrowed.fit_args(narrowed.points()[0])
    assert args[:4] == ["-c", MAIN, "-c", TINY] and "--trainer.max_steps=5" in args


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"configs": [MAIN], "grid": {"seed_everything": [0]}, "seeds": [1]}, "sweep.seeds"),
        ({"configs": [MAIN], "grid": {}}, "sweep.grid is empty"),
        ({"configs": [MAIN], "grid": {"seed_everything": []}}, "sweep.grid.seed_everything"),
        (
            {"configs": ["sweeps/nowhere.yaml"], "grid": {"seed_everything": [0]}},
            "nowhere.yaml not found",
        ),
    ],
    ids=["unknown-sweep-key", "empty-grid", "empty-axis", "missing-config"],
)
def test_bad_sweep_files_fail_naming_the_key(tmp_path, spec, message):
    with pytest.raises(SweepError, match=message):
        load_sweep(write_sweep(tmp_path, spec))


def test_an_unknown_grid_key_fails_before_anything_runs(tmp_path, capsys):
    path = write_sweep(
        tmp_path, {"configs": [MAIN, TINY], "grid": {"model.init_args.lambda_gep": [1.0]}}
    )
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", str(path), "--out", str(tmp_path / "runs")])
    assert exit_info.value.code == 2 and "lambda_gep" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing launched, no folder made


@pytest.mark.parametrize("path", SWEEP_FILES, ids=lambda p: p.stem)
def test_every_generated_command_line_parses(path, tmp_path):
    sweep = load_sweep(path)
    check_command_lines(sweep, tmp_path)  # the local launcher's lines, model and data built
    # the wandb agent's lines: ${args} becomes --key=value with Python's str of each value
    definition = wandb_definition(sweep)
    command = definition["command"]
    assert command[:5] == ["${env}", "${interpreter}", "-m", "wbvs_lightning", "fit"]
    assert command[-1] == "${args}" and "sweeps/wandb.yaml" in command
    parameters = definition["parameters"]
    for combo in itertools.product(*(p["values"] for p in parameters.values())):
        args = [f"--{key}={value}" for key, value in zip(parameters, combo, strict=True)]
        config = ParseOnlyCLI(args=command[5:-1] + args).config
        for key, value in zip(parameters, combo, strict=True):
            parsed = config[key]
            assert getattr(parsed, "class_path", parsed) == value
        assert "WandbLogger" in config["trainer"]["logger"]["class_path"]


def test_a_sweep_runs_skips_finished_points_resumes_and_records_a_crash(tmp_path, capsys):
    """Point 1 diverges on purpose (max_loss below any loss), point 2 trains; the crash is in
    the index and the rest of the sweep went on."""
    grid = {"model.init_args.max_loss": [1e-9, 1e4]}
    path = write_sweep(tmp_path, {"configs": [MAIN, TINY], "grid": grid})
    cache = f"data.cache_dir={tmp_path / 'cache'}"
    sweep = load_sweep(path, overrides=[cache])
    out = tmp_path / "runs"
    rows = run_sweep(sweep, out)
    assert [r["status"] for r in rows] == ["failed", "finished"]
    assert "exit code 2" in rows[0]["error"] and "training loss is" in rows[0]["error"]
    index = json.loads((out / "my_sweep" / "index.json").read_text())
    assert [r["status"] for r in index] == ["failed", "finished"]
    assert (out / "my_sweep" / "index.csv").is_file()
    finished = out / "my_sweep" / rows[1]["point"]
    assert {"config.yaml", "metrics.csv", "point.json", "fit.log"} <= {
        p.name for p in finished.iterdir()
    }
    assert rows[1]["rot_err_median"] > 0 and rows[1]["step"] == 3

    log_size = (finished / "fit.log").stat().st_size
    state = json.loads((finished / "point.json").read_text())
    rows = run_sweep(sweep, out)  # finished: skipped; failed: run again (and fails again)
    assert (finished / "fit.log").stat().st_size == log_size
    assert [r["status"] for r in rows] == ["failed", "finished"]

    state["status"] = "running"  # as if the launcher had been killed mid-run
    (finished / "point.json").write_text(json.dumps(state))
    run_sweep(sweep, out)
    commands = [
        line for line in (finished / "fit.log").read_text().splitlines() if line[:2] == "$ "
    ]
    assert len(commands) == 2 and "--ckpt_path=" in commands[-1]
    assert json.loads((finished / "point.json").read_text())["status"] == "finished"

    narrowed = load_sweep(path, overrides=[cache, "model.init_args.max_loss=10000.0"])
    run_sweep(narrowed, out)  # a narrower launch keeps the other points in the index
    assert len(json.loads((out / "my_sweep" / "index.json").read_text())) == 2

    main(["report-sweep", str(out / "my_sweep"), "--out", str(tmp_path / "ablations")])
    table = capsys.readouterr().out
    table = " ".join(table.split())  # without the padding
    assert "| max_loss | seeds | not finished |" in table and "| 1e-09 | 0 | 1 |" in table
    copied = (tmp_path / "ablations" / "my_sweep.csv").read_text()
    assert "run_dir" not in copied and "training loss is" in copied

    with pytest.raises(SweepError, match="other arguments"):  # never overwrite a finished run
        run_sweep(load_sweep(path, overrides=[cache, "trainer.max_steps=4"]), out)


def fake_fit_python(tmp_path: Path) -> Path:
    """A stand-in for python whose ``fit`` only writes a checkpoint into the run folder."""
    fake_python = tmp_path / "fake_python"
    fake_python.write_text(
        "#!/usr/bin/env bash\n"
        'for a in "$@"; do case $a in --trainer.logger.init_args.save_dir=*) s=${a#*=};;\n'
        "  --trainer.logger.init_args.name=*) n=${a#*=};; --trainer.logger.init_args.version=*)"
        " v=${a#*=};; esac; done\n"
        'd="$s/$n/$v"; mkdir -p "$d/checkpoints"; date +%s.%N > "$d/start"; sleep 1\n'
        'touch "$d/checkpoints/last.ckpt"; date +%s.%N > "$d/end"\n'
    )
    fake_python.chmod(0o755)
    return fake_python


def test_a_truncated_index_and_an_edited_config(tmp_path):
    """A half-written index.json (an older launcher killed while writing) does not stop a
    relaunch; a config edited since a point ran is not mixed with that point's run."""
    config = tmp_path / "tiny_copy.yaml"
    config.write_text(Path(TINY).read_text())
    path = write_sweep(tmp_path, {"configs": [MAIN, str(config)], "grid": {"seed_everything": [0]}})
    out, python = tmp_path / "runs", str(fake_fit_python(tmp_path))
    run_sweep(load_sweep(path), out, python=python)
    index = out / "my_sweep" / "index.json"
    index.write_text(index.read_text()[:40])
    rows = run_sweep(load_sweep(path), out, python=python)
    assert [row["status"] for row in rows] == ["finished"]
    assert json.loads(index.read_text())[0]["status"] == "finished"
    assert not list((out / "my_sweep").glob("*.tmp"))
    config.write_text(config.read_text() + "seed_everything: 3\n")
    with pytest.raises(SweepError, match="other contents of"):
        run_sweep(load_sweep(path), out, python=python)


def test_jobs_run_points_at_the_same_time(tmp_path):
    """With --jobs 2 two points overlap (a stand-in for python that only writes a checkpoint)."""
    fake_python = fake_fit_python(tmp_path)
    path = write_sweep(tmp_path, {"configs": [MAIN, TINY], "grid": {"seed_everything": [0, 1]}})
    out = tmp_path / "runs"
    rows = run_sweep(load_sweep(path), out, jobs=2, python=str(fake_python))
    assert [r["status"] for r in rows] == ["finished", "finished"]
    times = [
        [float((out / "my_sweep" / r["point"] / name).read_text()) for name in ("start", "end")]
        for r in rows
    ]
    assert max(start for start, _ in times) < min(end for _, end in times)

"""LightningCLI: every sweep instantiates, short fits of both modules, resume, divergence, DDP."""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from lightning.pytorch.callbacks import Callback

from wbvs_lightning.cli import TOOLS, lightning_cli
from wbvs_lightning.models import AbsolutePoseModule, DivergenceError, EquivariantModule, RPRModule
from wbvs_lightning.nets import MLPTransformer
from wbvs_lightning.recipe import InputRecipe
from wbvs_lightning.runs import load_run

ROOT = Path(__file__).resolve().parents[1]
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")
# every config that overrides the main job (segment.yaml stands alone: another model and data,
# which segment_*.yaml override)
SWEEPS = sorted(
    p
    for p in (ROOT / "sweeps").glob("*.yaml")
    if p.name != "centering.yaml" and not p.name.startswith("segment")
)
SEGMENT_OVERRIDES = sorted((ROOT / "sweeps").glob("segment_*.yaml"))


def run_args(tmp_path: Path) -> list[str]:
    return [
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        f"--data.cache_dir={tmp_path / 'cache'}",
    ]


@pytest.mark.parametrize(
    "sweep", [None, *SWEEPS], ids=lambda p: "centering" if p is None else p.stem
)
def test_every_sweep_instantiates(sweep, tmp_path):
    configs = ["-c", MAIN] + ([] if sweep is None else ["-c", str(sweep)])
    cpu = ["--trainer.accelerator=cpu", "--trainer.devices=1", "--trainer.precision=32-true"]
    cli = lightning_cli(configs + cpu + run_args(tmp_path), run=False)
    assert cli.model.recipe == cli.datamodule.recipe  # linked, not copied
    first_comment = (sweep or Path(MAIN)).read_text().splitlines()[0]
    assert first_comment.startswith(
        (
            "# python -m wbvs_lightning fit -c sweeps/centering.yaml",
            "# python -m wbvs_lightning sweep",
        )
    )


def test_the_segmenter_config_trains_on_its_own_and_links_its_classes(tmp_path):
    """``fit -c sweeps/segment.yaml`` builds the segmenter, not the pose model; its classes and
    input size come from the data."""
    from wbvs_lightning.data.segmentation import SegmentationDataModule
    from wbvs_lightning.models import SegmentationModule

    segment = ROOT / "sweeps" / "segment.yaml"
    assert segment.read_text().startswith("# python -m wbvs_lightning fit -c sweeps/segment.yaml")
    cli = lightning_cli(["-c", str(segment), *run_args(tmp_path)], run=False)
    assert isinstance(cli.model, SegmentationModule)
    assert isinstance(cli.datamodule, SegmentationDataModule)
    assert cli.model.objects == cli.datamodule.object_ids and cli.model.num_classes == 7
    assert cli.model.image_size == cli.datamodule.image_size
    small = lightning_cli(
        ["-c", str(segment), "--data.objects=[009_gelatin_box]", "--data.image_size=64"]
        + run_args(tmp_path),
        run=False,
    )
    assert small.model.objects == ["009_gelatin_box"] and small.model.image_size == 64


@pytest.mark.parametrize("override", SEGMENT_OVERRIDES, ids=lambda p: p.stem)
def test_every_segmenter_override_trains_a_tiny_segmenter(override, tmp_path):
    from tests.segmenter import fit_segmenter

    first_comment = override.read_text().splitlines()[0]
    assert (
        first_comment
        == f"# python -m wbvs_lightning fit -c sweeps/segment.yaml -c {override.relative_to(ROOT)}"
    )
    checkpoint = fit_segmenter(tmp_path, "-c", str(override), "--trainer.max_steps=2")
    saved = yaml.safe_load((checkpoint.parents[1] / "config.yaml").read_text())
    for key, value in yaml.safe_load(override.read_text()).get("data", {}).items():
        resolved = saved["data"][key]  # the run saved what the override set
        assert resolved | value == resolved if isinstance(value, dict) else resolved == value


def fit(tmp_path: Path, *extra: str) -> Path:
    lightning_cli(["fit", "-c", MAIN, "-c", TINY, *run_args(tmp_path), *extra])
    return next((tmp_path / "runs").glob("*/version_*"))


@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["-c", str(ROOT / "sweeps" / "rpr.yaml")],
        ["-c", str(ROOT / "sweeps" / "abs_pose.yaml")],
        ["-c", str(ROOT / "sweeps" / "appearance.yaml")],
    ],
    ids=["group", "rpr", "abs_pose", "appearance"],
)
def test_short_fit_saves_config_checkpoints_and_metrics(tmp_path, extra):
    run = fit(tmp_path, *extra)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["data"]["render"]["image_size"] == 32  # the resolved config of the run
    hparams = yaml.safe_load((run / "hparams.yaml").read_text())
    assert hparams["recipe"]["image_size"] == 32 and hparams["recipe"]["centering"] is True
    assert {"best.ckpt", "last.ckpt"} <= {p.name for p in (run / "checkpoints").iterdir()}
    metrics = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {
        "train/loss",
        "val/rot_err_median",
        "val/identity_err_median",
        "val/rot_err_median/003_cracker_box",
    } <= set(metrics)
    joined = " ".join(extra)
    module = (
        RPRModule
        if "rpr" in joined
        else AbsolutePoseModule
        if "abs_pose" in joined
        else EquivariantModule
    )
    assert module.__name__ in saved["model"]["class_path"]


def test_the_paper_networks_fit_starts_from_a_fit_and_holds_its_weights(tmp_path, checkpoint):
    """``sweeps/mlp.yaml``: the extractor starts from another fit's checkpoint and, while held,
    keeps its trunk (weights and statistics) as saved while ``h`` learns; the run reloads once
    that file is gone; without it the fit is refused, saying what to set."""
    pretext = tmp_path / "pretext.ckpt"
    shutil.copy(checkpoint, pretext)
    mlp = ["-c", str(ROOT / "sweeps" / "mlp.yaml"), "--trainer.max_steps=3"]
    mlp += ["--model.init_args.hold_pretrained_steps=3"]
    run = fit(tmp_path, *mlp, f"--model.init_args.extractor.init_args.weights={pretext}")
    saved = torch.load(pretext, weights_only=True)["state_dict"]
    pretext.unlink()
    model = load_run(run / "checkpoints" / "last.ckpt").model
    assert isinstance(model.transformer, MLPTransformer) and model.transformer.points is not None
    extractor = {k: v for k, v in model.state_dict().items() if k.startswith("extractor.")}
    assert len(extractor) > 100  # the trunk and the MLP, every one as the other fit saved it
    assert all(torch.equal(value, saved[key]) for key, value in extractor.items())
    assert model.transformer.net[-1].weight.abs().sum() > 0  # h learnt (it starts at zero)
    with pytest.raises(ValueError, match="extractor.init_args.weights"):
        fit(tmp_path / "without", *mlp)


@pytest.mark.parametrize("baseline", ["rpr.yaml", "abs_pose.yaml"])
def test_a_baseline_trains_its_head_on_a_held_trunk(tmp_path, checkpoint, baseline):
    """``sweeps/held_trunk.yaml``: Table I's supervised baselines start from the main job's
    extractor and keep it (weights and statistics) as saved while held: the optimiser moves
    the regressor alone. Without those weights the fit is refused."""
    configs = [
        "-c",
        str(ROOT / "sweeps" / baseline),
        "-c",
        str(ROOT / "sweeps" / "held_trunk.yaml"),
    ]
    run = fit(
        tmp_path,
        *configs,
        "--trainer.max_steps=3",
        "--model.init_args.hold_pretrained_steps=3",
        f"--model.init_args.extractor.init_args.weights={checkpoint}",
    )
    checkpoint_saved = torch.load(checkpoint, weights_only=True)["state_dict"]
    last = run / "checkpoints" / "last.ckpt"
    model = load_run(last).model
    trunk = {k: v for k, v in model.state_dict().items() if k.startswith("extractor.trunk.")}
    assert len(trunk) > 100
    assert all(torch.equal(value, checkpoint_saved[key]) for key, value in trunk.items())
    moments = torch.load(last, weights_only=True)["optimizer_states"][0]["state"]
    names = [name for name, _ in model.named_parameters()]
    updated = {names[i] for i, state in moments.items() if state["exp_avg"].abs().sum() > 0}
    assert updated == {name for name in names if name.startswith("regressor.")}
    with pytest.raises(ValueError, match="extractor.init_args.weights"):
        fit(tmp_path / "without", *configs, "--trainer.max_steps=3")


def test_fit_learns_on_a_fixed_batch():
    """A few steps on one repeated batch lower the equivariance loss (shapes, grads, optimiser)."""
    torch.manual_seed(0)
    from wbvs_lightning.nets import FeatureExtractor

    model = EquivariantModule(
        FeatureExtractor(feature_dim=12, hidden_dim=32),
        recipe=InputRecipe(32, 1, 45.0, True, 0.7, True),
    )
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    batch = {
        "image_src": torch.rand(8, 3, 32, 32),
        "image_tar": torch.rand(8, 3, 32, 32),
        "pose": torch.tensor([[0, 0, 0, 0.9, 0.3, 0.3, 0.1]]).expand(8, 7),
        "object_index": torch.zeros(8, dtype=torch.long),
    }
    model.log_dict = model.log = lambda *args, **kwargs: None
    model.check_loss = lambda loss: None
    losses = []
    for _ in range(15):
        loss = model.training_step(batch, 0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]


def test_resume_from_checkpoint(tmp_path):
    run = fit(tmp_path)
    last = run / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=False)["global_step"] == 3
    cli = lightning_cli(
        [
            "fit",
            "-c",
            MAIN,
            "-c",
            TINY,
            *run_args(tmp_path),
            "--trainer.max_steps=5",
            f"--ckpt_path={last}",
        ]
    )
    assert cli.trainer.global_step == 5  # 3 restored + 2 more


class PoisonWeights(Callback):
    """Turns the weights to NaN after the first validation, as a diverging run would."""

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if trainer.global_step == 4:
            with torch.no_grad():
                next(module.parameters()).fill_(float("nan"))


def test_divergence_stops_with_a_message_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    from wbvs_lightning.experiments.lightning import WBVSCLI

    original = WBVSCLI.instantiate_trainer

    def with_poison(self, **kwargs):
        trainer = original(self, **kwargs)
        trainer.callbacks.append(PoisonWeights())
        return trainer

    monkeypatch.setattr(WBVSCLI, "instantiate_trainer", with_poison)
    with pytest.raises(DivergenceError, match="Last good checkpoint: .*last.ckpt"):
        fit(tmp_path, "--trainer.max_steps=8")
    checkpoint = torch.load(
        next((tmp_path / "runs").glob("*/version_*")) / "checkpoints" / "last.ckpt",
        weights_only=False,
    )
    assert checkpoint["global_step"] == 3
    assert all(
        torch.isfinite(v).all() for v in checkpoint["state_dict"].values() if v.is_floating_point()
    )


def test_bad_config_values_fail_at_start(tmp_path):
    with pytest.raises((SystemExit, ValueError)):
        lightning_cli(
            ["fit", "-c", MAIN, "-c", TINY, *run_args(tmp_path), "--model.init_args.lambda_geo=-1"]
        )
    with pytest.raises(ValueError, match="feature_dim"):
        lightning_cli(
            [
                "-c",
                MAIN,
                "-c",
                TINY,
                *run_args(tmp_path),
                "--model.init_args.extractor.init_args.feature_dim=0",
            ],
            run=False,
        )


def test_checkpoint_and_data_of_different_sizes_are_refused(tmp_path):
    run = fit(tmp_path)
    with pytest.raises(ValueError, match="data.render.image_size=48 \\(trained with 32\\)"):
        lightning_cli(
            [
                "validate",
                "-c",
                MAIN,
                "-c",
                TINY,
                *run_args(tmp_path),
                "--data.render.image_size=48",
                f"--ckpt_path={run / 'checkpoints' / 'last.ckpt'}",
            ]
        )


@pytest.mark.slow
def test_ddp_on_two_cpu_processes(tmp_path):
    command = [
        sys.executable,
        "-m",
        "wbvs_lightning",
        "fit",
        "-c",
        MAIN,
        "-c",
        TINY,
        *run_args(tmp_path),
        "--trainer.strategy=ddp",
        "--trainer.accelerator=cpu",
        "--trainer.devices=2",
        "--data.val_pairs=3",  # 2 and 1 pairs on the two ranks
    ]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    run = next((tmp_path / "runs").glob("*/version_*"))
    assert (run / "checkpoints" / "last.ckpt").exists()
    with open(run / "metrics.csv") as handle:
        medians = [row["val/rot_err_median"] for row in csv.DictReader(handle)]
    medians = [m for m in medians if m]
    assert medians and all(0 <= float(m) <= 180 for m in medians)


@pytest.mark.slow
def test_wandb_logger_works_offline(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    lightning_cli(
        [
            "fit",
            "-c",
            MAIN,
            "-c",
            TINY,
            "-c",
            str(ROOT / "sweeps" / "wandb.yaml"),
            f"--trainer.logger.init_args.save_dir={tmp_path}",
            f"--data.cache_dir={tmp_path / 'cache'}",
        ]
    )
    runs = list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 1 and runs[0].stat().st_size > 0


def test_seed_everything_changes_the_model_and_data_seed_the_data(tmp_path):
    """A run's seed is its initialisation (and shuffling); data.seed is its dataset (bank views,
    val/test pairs, the train pair stream). Both are in the saved config."""

    def build(*extra: str):
        cli = lightning_cli(["-c", MAIN, "-c", TINY, *run_args(tmp_path), *extra], run=False)
        first = cli.datamodule.dataset("train")[0]
        return next(cli.model.parameters()).detach().clone(), first

    weights, pair = build("--seed_everything=0")
    other_weights, same_pair = build("--seed_everything=1")
    assert not torch.equal(weights, other_weights)
    assert torch.equal(pair["image_src"], same_pair["image_src"])
    _, other_pair = build("--seed_everything=0", "--data.seed=1")
    assert not torch.equal(pair["image_src"], other_pair["image_src"])


@pytest.mark.parametrize("tool", list(TOOLS))
def test_a_tools_options_are_its_signature(tool, capsys):
    """``--print_config`` shows every parameter of the tool's function with its default, and
    nothing else: the signature is the one place a tool's options are set."""
    import dataclasses
    import inspect

    from wbvs_lightning.cli import main, tool_parser

    parameters = inspect.signature(TOOLS[tool]).parameters
    required = {
        name: ["a"] if "list" in str(p.annotation) else "a"
        for name, p in parameters.items()
        if p.default is inspect.Parameter.empty
    }
    argv = [f"--{name}={json.dumps(value)}" for name, value in required.items()]
    positional = [p for p in tool_parser(tool)._actions if not p.option_strings]
    argv = [a for a in argv if a.split("=")[0][2:] not in {p.dest for p in positional}]
    argv += [v for p in positional for v in (["a"] if p.dest in required else [])]
    with pytest.raises(SystemExit) as exit_info:
        main([tool, *argv, "--print_config"])
    assert exit_info.value.code == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert set(printed) == set(parameters)
    for name, parameter in parameters.items():
        default = parameter.default
        if default is inspect.Parameter.empty:
            continue
        if dataclasses.is_dataclass(default):
            default = json.loads(json.dumps(dataclasses.asdict(default)))
        elif isinstance(default, tuple | Path):
            default = (
                json.loads(json.dumps(default)) if isinstance(default, tuple) else str(default)
            )
        assert printed[name] == default, name


@pytest.mark.slow
def test_a_run_killed_and_resumed_ends_as_an_uninterrupted_one(tmp_path):
    """Killed (``os._exit``, as ``kill -9``) after its step-4 checkpoint, a fit resumed from
    ``last.ckpt`` ends with the same weights and val metric as one that ran through."""
    import subprocess
    import sys

    steps = ["--trainer.max_steps=8", "--trainer.val_check_interval=4"]

    def command(where: Path, *extra: str) -> list[str]:
        base = [sys.executable, "-m", "wbvs_lightning", "fit", "-c", MAIN, "-c", TINY]
        return [*base, *run_args(where), *steps, *extra]

    through = tmp_path / "through"
    subprocess.run(command(through), check=True, cwd=ROOT, capture_output=True)
    killed = tmp_path / "killed"
    dying = command(
        killed, "--trainer.callbacks+=tests.crash.DieAtStep", "--trainer.callbacks.step=5"
    )
    assert subprocess.run(dying, cwd=ROOT, capture_output=True).returncode == 137
    last = next(killed.glob("runs/*/version_0/checkpoints/last.ckpt"))
    assert torch.load(last, weights_only=True)["global_step"] == 4
    subprocess.run(
        command(killed, f"--ckpt_path={last}"), check=True, cwd=ROOT, capture_output=True
    )

    def final(root: Path, version: str) -> tuple[dict, float]:
        run = next(root.glob(f"runs/*/{version}"))
        state = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
        rows = (run / "metrics.csv").read_text().splitlines()
        header = rows[0].split(",")
        column = header.index("val/rot_err_median")
        values = [r.split(",")[column] for r in rows[1:] if r.split(",")[column]]
        return state["state_dict"], float(values[-1])

    weights, metric = final(through, "version_0")
    resumed_weights, resumed_metric = final(killed, "version_1")
    assert resumed_metric == pytest.approx(metric, abs=1e-4)
    for key, value in weights.items():
        torch.testing.assert_close(resumed_weights[key], value, atol=1e-5, rtol=1e-4)


def test_ctrl_c_is_one_line_and_exit_130_also_after_lightnings_own_shutdown(monkeypatch, capsys):
    """Lightning answers Ctrl-C in a fit with a graceful shutdown and ``sys.exit(1)``; the
    command line turns that, as any interrupt, into one line saying what was kept."""
    from wbvs_lightning import cli

    def interrupted_fit(argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            sys.exit(1)

    def interrupted_tool(name, argv):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "lightning_cli", interrupted_fit)
    monkeypatch.setattr(cli, "run_tool", interrupted_tool)
    for argv, words in (
        (["fit", "-c", MAIN], "checkpoints saved so far are kept"),
        (["sweep", "x.yaml"], "finished points are kept in the sweep's index.csv"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(argv)
        assert exit_info.value.code == 130
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("interrupted: ") and words in lines[0]


def test_ctrl_c_as_a_native_library_loads_is_an_interrupt_not_an_import_error(monkeypatch, capsys):
    """A native module whose init is hit by Ctrl-C fails with ``ImportError("initialization
    failed")`` raised from the ``KeyboardInterrupt``: one ``interrupted:`` line and 130; any
    other import error propagates."""
    from wbvs_lightning import cli

    def interrupted_load(name, argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            raise ImportError("initialization failed") from interrupt

    monkeypatch.setattr(cli, "run_tool", interrupted_load)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["servo", "--controller", "oracle"])
    assert exit_info.value.code == 130
    assert capsys.readouterr().err.strip().startswith("interrupted: ")

    def missing_library(name, argv):
        raise ImportError("No module named 'nothing'")

    monkeypatch.setattr(cli, "run_tool", missing_library)
    with pytest.raises(ImportError, match="nothing"):
        cli.main(["servo", "--controller", "oracle"])


def test_a_fit_is_the_segmenters_where_its_last_model_class_path_says_so(tmp_path):
    from wbvs_lightning.experiments.lightning import trains_segmenter

    segment = str(ROOT / "sweeps" / "segment.yaml")
    tiny = str(ROOT / "tests" / "fixtures" / "segment_tiny.yaml")  # no class_path: no change
    assert trains_segmenter(["fit", "-c", segment, "-c", tiny])
    assert trains_segmenter(["fit", f"--config={segment}"])
    assert not trains_segmenter(["fit", "-c", MAIN, "-c", TINY])
    assert not trains_segmenter(["fit", "-c", segment, "--model=wbvs_lightning.models.RPRModule"])
    assert trains_segmenter({"model": {"class_path": "wbvs_lightning.models.SegmentationModule"}})
    assert not trains_segmenter({"fit": {"model": {"class_path": "EquivariantModule"}}})

"""The one config system: LightningCLI (``class_path``/``init_args``, omegaconf interpolation)
with the values that data and model share linked, not copied."""

import sys
from pathlib import Path

import yaml
from lightning.pytorch.cli import LightningCLI

from ..data.datamodule import PairDataModule
from ..data.segmentation import SegmentationDataModule
from ..models import RelativePoseModule, SegmentationModule
from ..recipe import object_id_of
from ..runs import net_configs, read_checkpoint


def recipe_fields(render, pair) -> dict:
    """The model's input recipe from the data's render and pair settings (``Namespace``s or the
    dataclasses)."""
    return {key: getattr(render, key, None) for key in ("image_size", "supersample", "fov_deg")} | {
        key: getattr(pair, key, None) for key in ("centering", "object_size", "mask_background")
    }


LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")
CLI_KWARGS = {
    "model_class": RelativePoseModule,
    "subclass_mode_model": True,
    "datamodule_class": PairDataModule,
    # the data's EpochSampler shards across ranks itself; the MLP pose descent needs autograd
    "trainer_defaults": {"use_distributed_sampler": False, "inference_mode": False},
}


def check_run_config(config) -> dict:
    """Refuse, before anything is built, a run that would train nothing or resume another
    model's checkpoint; the hyperparameters of the checkpoint it resumes (``{}``: none)."""
    steps, epochs = config.trainer.max_steps, config.trainer.max_epochs
    if steps == 0 or (steps in (None, -1) and epochs == 0):
        raise ValueError(
            f"trainer.max_steps={steps}, trainer.max_epochs={epochs} train nothing: give at "
            "least one step (the main job: 3000)"
        )
    ckpt_path = config.get("ckpt_path")
    if ckpt_path is None or ckpt_path in ("last", "best", "hpc", "registry"):
        return {}
    hparams = read_checkpoint(Path(ckpt_path)).get("hyper_parameters", {})
    saved, wanted = hparams.get("_class_path", ""), config.model.class_path
    if saved and saved.rsplit(".", 1)[-1] != wanted.rsplit(".", 1)[-1]:
        raise ValueError(
            f"--ckpt_path={ckpt_path} holds a {saved.rsplit('.', 1)[-1]}, but this run's model "
            f"is {wanted.rsplit('.', 1)[-1]}: pass a checkpoint of the same model (or drop "
            "--ckpt_path)"
        )
    return hparams


class WBVSCLI(LightningCLI):
    """LightningCLI with the values that data and model share linked, not copied."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments(
            ("data.render", "data.pair"), "model.init_args.recipe", compute_fn=recipe_fields
        )
        parser.add_argument(
            "--sweep",
            type=dict | None,
            default=None,
            help="the grid of python -m wbvs_lightning sweep <file>; fit ignores it",
        )

    def _parse_ckpt_path(self) -> None:
        # checked before LightningCLI reads --ckpt_path's hyperparameters into the config,
        # which would make the run the checkpoint's model
        subcommand = self.config.get("subcommand")
        saved = check_run_config(self.config[subcommand] if subcommand else self.config)
        if "recipe" in saved:  # else saved before models kept one: the run's own config holds
            super()._parse_ckpt_path()

    def after_instantiate_classes(self) -> None:
        # The nets are modules, so the models do not save them as hyperparameters; recording
        # their configs lets a checkpoint rebuild itself (runs.load_run). ``config_dump`` is the
        # subcommand's resolved config, written when the model was instantiated.
        config = getattr(self, "config_dump", None) or {}
        self.model.hparams.update(net_configs(config.get("model", {})))
        super().after_instantiate_classes()


def object_ids_of(objects: list[str]) -> list[str]:
    return [object_id_of(o) for o in objects]


class SegmentCLI(WBVSCLI):
    """The segmenter's fit: ``SegmentationModule`` on ``SegmentationDataModule``, the classes
    and the input size linked from the data."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("data.objects", "model.init_args.objects", compute_fn=object_ids_of)
        parser.link_arguments("data.image_size", "model.init_args.image_size")
        parser.add_argument("--sweep", type=dict | None, default=None, help="ignored by fit")


SEGMENT_CLI_KWARGS = {
    "model_class": SegmentationModule,
    "subclass_mode_model": True,
    "datamodule_class": SegmentationDataModule,
}


def trains_segmenter(argv: list[str] | dict | None) -> bool:
    """Whether a LightningCLI command line (or config dict) has a ``SegmentationModule`` for
    its model: in the last ``-c``/``--config`` file or ``--model`` option that names one."""
    if isinstance(argv, dict):
        config = next((v for k, v in argv.items() if k in LIGHTNING_COMMANDS), argv)
        model = config.get("model") if isinstance(config, dict) else None
        return _is_segmenter(model)
    argv = sys.argv[1:] if argv is None else argv
    found = False
    for index, arg in enumerate(argv):
        key, equals, value = arg.partition("=")
        if not equals and index + 1 < len(argv):
            value = argv[index + 1]
        if key in ("-c", "--config") and Path(value).is_file():
            model = (yaml.safe_load(Path(value).read_text()) or {}).get("model")
            if isinstance(model, dict) and "class_path" in model:
                found = _is_segmenter(model)
        elif key in ("--model", "--model.class_path"):
            found = _is_segmenter(value)
    return found


def _is_segmenter(model) -> bool:
    name = model.get("class_path", "") if isinstance(model, dict) else str(model or "")
    return name.rsplit(".", 1)[-1] == SegmentationModule.__name__


class ParseOnlyCLI(WBVSCLI):
    """Parses a command line (without a subcommand) and builds nothing; its ``parser`` then
    checks further command lines. Parse errors raise instead of exiting."""

    def __init__(self, args: list[str]) -> None:
        parser_kwargs = {"parser_mode": "omegaconf", "exit_on_error": False}
        super().__init__(**CLI_KWARGS, parser_kwargs=parser_kwargs, args=args, run=False)

    def instantiate_classes(self) -> None:
        pass

    def after_instantiate_classes(self) -> None:
        pass


def lightning_cli(argv: list[str] | dict | None = None, run: bool = True) -> WBVSCLI:
    """Build (and by default run) the LightningCLI on ``argv`` (``fit -c ...``; default
    ``sys.argv``; or a config dict). With ``run=False`` ``argv`` has no subcommand and nothing
    is trained."""
    segmenter = trains_segmenter(argv)
    return (SegmentCLI if segmenter else WBVSCLI)(
        **(SEGMENT_CLI_KWARGS if segmenter else CLI_KWARGS),
        # parse errors raise, so the command line turns them into one line (cli.main)
        parser_kwargs={"parser_mode": "omegaconf", "exit_on_error": False},
        save_config_kwargs={"overwrite": True},
        args=argv,
        run=run,
    )

"""The one config system: LightningCLI (``class_path``/``init_args``, omegaconf interpolation)
with the values that data and model share linked, not copied."""

from pathlib import Path

from lightning.pytorch.cli import LightningCLI

from ..data.datamodule import PairDataModule
from ..models import RelativePoseModule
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
    return WBVSCLI(
        **CLI_KWARGS,
        # parse errors raise, so the command line turns them into one line (cli.main)
        parser_kwargs={"parser_mode": "omegaconf", "exit_on_error": False},
        save_config_kwargs={"overwrite": True},
        args=argv,
        run=run,
    )

"""Finished fit runs: a checkpoint rebuilt from the checkpoint file alone (its nets, its weights
and the data settings it was trained with), for the servo benchmark, the sweeps and notebooks."""

import io
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import yaml

from .files import RunError, read_checkpoint
from .models import (
    AbsolutePoseModule,
    EquivariantModule,
    RelativePoseModule,
    RPRModule,
    SegmentationModule,
)
from .models.base import checkpoint_recipe
from .recipe import InputRecipe, PairConfig, RenderConfig, object_id_of

# init arguments of the LightningModules that are nets (saved as class_path/init_args)
NET_ARGUMENTS = ("extractor", "transformer", "regressor", "net")
MODULES = {module.__name__: module for module in (EquivariantModule, RPRModule, AbsolutePoseModule)}


@dataclass
class TrainedRun:
    """A trained model (eval mode, on the CPU) with the render and pair settings of its data."""

    model: RelativePoseModule
    render: RenderConfig
    pair: PairConfig
    checkpoint: Path
    objects: list[str]  # the ids of the objects it was trained on

    @property
    def recipe(self) -> InputRecipe:
        return InputRecipe.of(self.render, self.pair)

    @property
    def name(self) -> str:
        """The run's logger name (``runs/<name>/version_N/checkpoints/x.ckpt``)."""
        return self.checkpoint.parent.parent.parent.name


def net_configs(model_config: dict) -> dict[str, dict]:
    """The nets' ``class_path``/``init_args`` of a model's resolved config (``config["model"]``)."""
    arguments = model_config.get("init_args", {})
    return {key: arguments[key] for key in NET_ARGUMENTS if isinstance(arguments.get(key), dict)}


def without_start_weights(nets: dict[str, dict]) -> dict[str, dict]:
    """``nets`` (``net_configs``) with their starting weights off (``weights``: ImageNet's, or
    another fit's checkpoint): a checkpoint holds its own, so none is downloaded or looked for."""
    return {
        key: {**net, "init_args": {**net["init_args"], "weights": None}}
        if net.get("init_args", {}).get("weights") is not None
        else net
        for key, net in nets.items()
    }


def _legacy_nets(checkpoint: Path) -> dict[str, dict]:
    """Nets of a checkpoint saved before they were recorded in it: from the run's config.yaml."""
    config = checkpoint.parent.parent / "config.yaml"
    if not config.is_file():
        raise RunError(
            f"{checkpoint} does not record its nets and {config} is missing: retrain it with "
            "this version, or keep the checkpoint inside its run folder"
        )
    return net_configs(yaml.safe_load(config.read_text()).get("model", {}))


def load_run(checkpoint: str | Path) -> TrainedRun:
    """Load a checkpoint written by ``fit``."""
    checkpoint = Path(checkpoint)
    state = read_checkpoint(checkpoint)
    saved = state.get("hyper_parameters") if isinstance(state, dict) else None
    data = state.get("datamodule_hyper_parameters") if isinstance(state, dict) else None
    if not saved or "_class_path" not in saved or not data:
        raise RunError(f"{checkpoint} is not a checkpoint of a wbvs_lightning fit run")
    module = MODULES.get(saved["_class_path"].rsplit(".", 1)[-1])
    if module is None and saved["_class_path"].endswith(SegmentationModule.__name__):
        raise RunError(
            f"{checkpoint} holds a segmenter, not a pose model: pass it as the segmenter "
            "(--segmenter, or load(..., segmenter=...))"
        )
    if module is None:
        raise RunError(
            f"{checkpoint} holds a {saved['_class_path']}, not one of {', '.join(MODULES)}"
        )
    nets = net_configs({"init_args": saved}) if "extractor" in saved else _legacy_nets(checkpoint)
    nets = without_start_weights(nets)
    source: Path | io.BytesIO = checkpoint
    if "recipe" not in saved:  # saved before models kept one recipe for image_size and centred
        for key in ("image_size", "centred"):
            saved.pop(key, None)
        saved["recipe"] = asdict(checkpoint_recipe(state))
        source = io.BytesIO()
        torch.save(state, source)
        source.seek(0)
    try:
        model = module.load_from_checkpoint(source, map_location="cpu", weights_only=True, **nets)
    except (ValueError, RuntimeError, TypeError, KeyError) as error:
        raise RunError(f"{checkpoint} cannot be rebuilt as a model ({error})") from None
    render = RenderConfig(**data["render"])
    pair = PairConfig(**data["pair"])
    objects = [object_id_of(o) for o in data.get("objects", [])]
    return TrainedRun(model.eval(), render, pair, checkpoint, objects)


def load_segmenter(checkpoint: str | Path) -> SegmentationModule:
    """The segmenter of a ``fit -c sweeps/segment.yaml`` checkpoint (eval mode, on the CPU)."""
    checkpoint = Path(checkpoint)
    saved = read_checkpoint(checkpoint).get("hyper_parameters") or {}
    kind = str(saved.get("_class_path", "")).rsplit(".", 1)[-1]
    if kind != SegmentationModule.__name__:
        raise RunError(
            f"{checkpoint} holds {'a ' + kind if kind else 'no model of this project'}, not a "
            "segmenter: pass a checkpoint of fit -c sweeps/segment.yaml"
        )
    try:
        module = SegmentationModule.load_from_checkpoint(
            checkpoint, map_location="cpu", weights_only=True
        )
    except (ValueError, RuntimeError, TypeError, KeyError) as error:
        raise RunError(f"{checkpoint} cannot be rebuilt as a segmenter ({error})") from None
    return module.eval()

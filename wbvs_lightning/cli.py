"""Command line: ``python -m wbvs_lightning <command>``.

``fit``, ``validate``, ``test`` and ``predict`` go to LightningCLI (``-c config.yaml``,
``class_path``/``init_args``, omegaconf interpolation); the other commands are the tools of
``experiments/tools.py``, whose options come from their signatures (jsonargparse): ``--help``,
``--config <yaml>``, ``--print_config``; ``--a-b`` is read as ``--a_b``.
"""

import atexit
import inspect
import json
import logging
import os
import sys
import typing
from pathlib import Path

import docstring_parser
from jsonargparse import ActionConfigFile, ActionYesNo, ArgumentError, ArgumentParser

from .experiments import bench_tools, tools
from .experiments.lightning import LIGHTNING_COMMANDS, lightning_cli
from .files import LockedError
from .interrupts import interrupted_import
from .sim.assets import AssetError
from .sim.mitsuba_scene import RendererMissing

__all__ = ["TOOLS", "lightning_cli", "main", "tool_parser"]

# command name -> tool (``experiments/tools.py`` and ``bench_tools.py``);
# ``python -m wbvs_lightning <name> --help`` shows its options
TOOLS = {
    "preview": tools.preview,
    "bench-data": bench_tools.bench_data,
    "bench-bank": bench_tools.bench_bank,
    "bench-train": bench_tools.bench_train,
    "bench-segment": bench_tools.bench_segment,
    "bench-estimate": bench_tools.bench_estimate,
    "bench-elevation": bench_tools.bench_elevation,
    "bench-free-camera": bench_tools.bench_free_camera,
    "compare-worlds": bench_tools.compare_worlds,
    "report-training": tools.report_training,
    "servo": tools.servo,
    "make-episodes": tools.make_episodes,
    "export-views": tools.export_views,
    "report-servo": tools.report_servo,
    "sweep": tools.sweep,
    "report-sweep": tools.report_sweep,
}
# a tool parameter of this name takes the fit's command line given after ``--``
FIT_ARGS = "fit_args"


def _summary(function) -> str:
    return inspect.getdoc(function).split("\n\n")[0]


def tool_parser(name: str) -> ArgumentParser:
    """The options of tool ``name``, from its function's signature and docstring: a parameter
    without a default is positional, or a required option if keyword-only; a list takes
    several values (``--objects a b``), a fixed tuple (or one that may be None) its count
    (``--baseline_deg 30 150``); a
    bool is a flag (``--overwrite`` / ``--no_overwrite``); a dataclass gives nested options
    (``--loop.max_steps``)."""
    function = TOOLS[name]
    parser = ArgumentParser(
        prog=f"python -m wbvs_lightning {name}", description=_summary(function), exit_on_error=False
    )
    parser.add_argument("--config", action=ActionConfigFile, help="a YAML of these options")
    helps = {p.arg_name: p.description for p in docstring_parser.parse(function.__doc__).params}
    own = {}
    for parameter in inspect.signature(function).parameters.values():
        kind, default = parameter.annotation, parameter.default
        required = default is inspect.Parameter.empty
        item = None if parameter.name == FIT_ARGS else _list_item(kind)
        inner = _optional_inner(kind)
        fixed = typing.get_args(inner) if typing.get_origin(inner) is tuple else ()
        if kind is bool:
            own[parameter.name] = {"action": ActionYesNo, "default": default}
        elif item is not None:
            own[parameter.name] = {"type": item, "nargs": "+"}
        elif fixed and Ellipsis not in fixed and len(set(fixed)) == 1:  # tuple[float, float]
            own[parameter.name] = {"type": fixed[0], "nargs": len(fixed)}
        elif required:
            own[parameter.name] = {"type": kind}
        else:
            continue
        positional = required and parameter.kind is not inspect.Parameter.KEYWORD_ONLY
        if not required:  # argparse fills a tuple's items in place: give it a list
            own[parameter.name]["default"] = list(default) if fixed and default else default
        elif not positional:
            own[parameter.name]["required"] = True
        flag = parameter.name if positional else f"--{parameter.name}"
        parser.add_argument(flag, help=helps.get(parameter.name), **own[parameter.name])
    parser.add_function_arguments(function, skip=set(own))
    return parser


def _optional_inner(kind):
    """``X`` of ``X | None``, else ``kind``."""
    options = [k for k in typing.get_args(kind) if k is not type(None)]
    return (
        options[0] if typing.get_origin(kind) not in (list, tuple) and len(options) == 1 else kind
    )


def _list_item(kind):
    """``X`` of ``list[X]`` or ``list[X] | None``, else ``None``."""
    kind = _optional_inner(kind)
    return typing.get_args(kind)[0] if typing.get_origin(kind) is list else None


def tool_arguments(name: str, argv: list[str]) -> list[str]:
    """``argv`` with ``--a-b`` written ``--a_b`` and, for a tool with ``fit_args``, what follows
    ``--`` passed as that list."""
    separator = argv.index("--") if "--" in argv else len(argv)
    own = [_underscored(arg) for arg in argv[:separator]]
    fit = argv[separator + 1 :]
    if fit and FIT_ARGS not in inspect.signature(TOOLS[name]).parameters:
        raise ValueError(f"{name} takes no arguments after -- (see {name} --help)")
    return own + ([f"--{FIT_ARGS}={json.dumps(fit)}"] if fit else [])


def _underscored(arg: str) -> str:
    if not arg.startswith("--"):
        return arg
    key, equals, value = arg.partition("=")
    return "--" + key[2:].replace("-", "_") + equals + value


def run_tool(name: str, argv: list[str]) -> None:
    parser = tool_parser(name)
    config = parser.parse_args(tool_arguments(name, argv))
    values = parser.instantiate(config)
    parameters = inspect.signature(TOOLS[name]).parameters
    TOOLS[name](**{key: values[key] for key in parameters})


PACKAGE_DIR = Path(__file__).resolve().parent
# what the project raises for inputs a user can fix (config values, assets, episodes, runs)
USER_ERRORS = (
    ValueError,
    FileNotFoundError,
    FileExistsError,
    PermissionError,
    MemoryError,
    FloatingPointError,
    AssetError,
    LockedError,
    RendererMissing,
)
# what an interrupted command leaves on disk, and how to go on
INTERRUPTED = {
    "fit": "the checkpoints saved so far are kept in the run's checkpoints/ folder; resume with "
    "the same command and --ckpt_path=<its last.ckpt>",
    "servo": "every finished episode is kept in the run folder's episodes.csv; rerun the same "
    "command to resume",
    "sweep": "finished points are kept in the sweep's index.csv; rerun the same command to resume",
    "export-views": "a bank whose build finished is kept in the cache; rerun the same command",
}


def is_user_error(error: BaseException) -> bool:
    """One of the project's own checks: a ``USER_ERRORS`` kind raised from this package's code
    (the innermost frame is here), not from a library underneath."""
    if not isinstance(error, USER_ERRORS) or error.__traceback__ is None:
        return False
    frame = error.__traceback__
    while frame.tb_next is not None:
        frame = frame.tb_next
    return Path(frame.tb_frame.f_code.co_filename).resolve().is_relative_to(PACKAGE_DIR)


def user_error_message(error: BaseException) -> str | None:
    """The one line for ``error``: the project's own check, also where a library (the config
    parser) wrapped it, or a config parse error; ``None`` for anything unexpected."""
    chain = []
    while error is not None and error not in chain:
        chain.append(error)
        error = error.__cause__ or error.__context__
    for cause in reversed(chain):
        if is_user_error(cause):
            return " ".join(str(cause).split())
    if isinstance(chain[0], ArgumentError):
        return f"{' '.join(str(chain[0]).split())} (see --help)"
    return None


def main(argv: list[str] | None = None) -> None:
    """Run a command; the project's own errors become one line ``error: ...`` and exit status
    2 (``--debug`` or ``WBVS_DEBUG=1`` keeps their traceback); Ctrl-C one line ``interrupted:
    <what was kept, how to go on>`` and exit status 130; other exceptions propagate."""
    from_command_line = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("WBVS_DEBUG", "") not in ("", "0")
    argv = [arg for arg in argv if arg != "--debug"]
    try:
        run_command(argv, from_command_line)
    except KeyboardInterrupt:
        exit_interrupted(argv[0] if argv else "", from_command_line)
    except Exception as error:
        if interrupted_import(error):
            exit_interrupted(argv[0] if argv else "", from_command_line)
        message = None if debug else user_error_message(error)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


def exit_interrupted(command: str, from_command_line: bool) -> None:
    """Exit 130 with one line after Ctrl-C.

    From the command line the process ends without the interpreter's teardown (the exit
    handlers, wandb's and logging's, still run; every file was closed as the interrupt
    unwound). The interrupted run's frames still hold its SAPIEN scenes, and SAPIEN's
    ``Scene.__del__`` crashes when a garbage collection frees them in a cycle's order (a
    segfault or a heap error instead of 130)."""
    kept = INTERRUPTED.get(command, "nothing is half-written; rerun the same command")
    print(f"interrupted: {kept}", file=sys.stderr)
    if not from_command_line:
        sys.exit(130)
    sys.stdout.flush()
    sys.stderr.flush()
    atexit._run_exitfuncs()
    os._exit(130)


def _without_lightnings_interrupt_notice(record: logging.LogRecord) -> bool:
    """Drop Lightning's own Ctrl-C notice: ``main`` prints the one line of an interrupt."""
    return "Detected KeyboardInterrupt" not in record.getMessage()


def run_command(argv: list[str], from_command_line: bool) -> None:
    os.environ.setdefault("WANDB_MODE", "offline")
    if argv and argv[0] in LIGHTNING_COMMANDS:
        if from_command_line:  # LightningCLI reads sys.argv (its prog name), without --debug
            sys.argv = [sys.argv[0], *argv]
        for handler in logging.getLogger("lightning.pytorch").handlers:
            handler.addFilter(_without_lightnings_interrupt_notice)
        try:
            lightning_cli(None if from_command_line else argv)
        except SystemExit as exit:
            # Lightning shuts down gracefully on Ctrl-C, then exits 1 inside its handler
            if isinstance(exit.__context__, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            raise
        return
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in TOOLS:
        lines = "\n".join(
            [
                f"  {name:<16} LightningCLI: -c <config.yaml>, see --help"
                for name in LIGHTNING_COMMANDS
            ]
            + [f"  {name:<16} {_summary(tool)}" for name, tool in TOOLS.items()]
        )
        print(f"usage: python -m wbvs_lightning <command> [options]\n\ncommands:\n{lines}")
        sys.exit(0 if argv and argv[0] in ("-h", "--help") else 2)
    run_tool(argv[0], argv[1:])

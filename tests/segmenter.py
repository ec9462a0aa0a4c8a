"""A tiny segmenter trained through the CLI, for tests that need a real checkpoint."""

from pathlib import Path

from wbvs_lightning.cli import lightning_cli

ROOT = Path(__file__).resolve().parents[1]
SEGMENT = str(ROOT / "sweeps" / "segment.yaml")
SEGMENT_TINY = str(ROOT / "tests" / "fixtures" / "segment_tiny.yaml")


def fit_segmenter(folder: Path, *extra: str) -> Path:
    """Train ``sweeps/segment.yaml`` with the tiny overrides into ``folder``; its last.ckpt."""
    lightning_cli(
        [
            "fit",
            "-c",
            SEGMENT,
            "-c",
            SEGMENT_TINY,
            f"--trainer.logger.init_args.save_dir={folder / 'runs'}",
            f"--data.cache_dir={folder / 'cache'}",
            *extra,
        ]
    )
    return next((folder / "runs").glob("*/version_*")) / "checkpoints" / "last.ckpt"

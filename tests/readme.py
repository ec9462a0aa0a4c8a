"""The README's Python examples, as its tests run them."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_example(marker: str) -> str:
    """The first ```python block of the README that holds ``marker``."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    return next(block for block in blocks if marker in block)


def link_checkpoints(example: str, folder: Path, checkpoint: Path, segmenter: Path) -> None:
    """The example's checkpoint paths (``ckpt... = "<path>"`` and ``segmenter="<path>"``),
    relative to ``folder``, made links to the test's ``checkpoint`` and ``segmenter``."""
    paths = (
        re.search(r'ckpt[^=]*= "([^"]+)"', example).group(1),
        re.search(r'segmenter="([^"]+)"', example).group(1),
    )
    for path, target in zip(paths, (checkpoint, segmenter), strict=True):
        (folder / path).parent.mkdir(parents=True)
        (folder / path).symlink_to(target)

"""Small meshes written on the fly: a textured box (a custom object) and broken ones."""

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image


def textured_box(path: Path, extents=(0.08, 0.05, 0.12), textured: bool = True) -> Path:
    """A box of ``extents`` (metres) with a random texture, saved as ``path`` (.glb, .obj...)."""
    box = trimesh.creation.box(extents=extents)
    box.unmerge_vertices()
    if textured:
        rng = np.random.default_rng(0)
        image = Image.fromarray((rng.random((64, 64, 3)) * 255).astype(np.uint8))
        box.visual = trimesh.visual.TextureVisuals(
            uv=rng.random((len(box.vertices), 2)), image=image
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    box.export(path)
    return path

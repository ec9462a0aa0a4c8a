"""Thin LightningModules: they receive their nets and own loss, metrics, logging, optimisers."""

from .absolute import AbsolutePoseModule
from .base import DivergenceError, RelativePoseModule
from .equivariant import EquivariantModule
from .rpr import RPRModule
from .segmentation import SegmentationModule

__all__ = [
    "AbsolutePoseModule",
    "DivergenceError",
    "EquivariantModule",
    "RPRModule",
    "RelativePoseModule",
    "SegmentationModule",
]

"""Thin LightningModules: they receive their nets and own loss, metrics, logging, optimisers."""

from .base import DivergenceError, RelativePoseModule
from .equivariant import EquivariantModule
from .rpr import RPRModule

__all__ = ["DivergenceError", "EquivariantModule", "RPRModule", "RelativePoseModule"]

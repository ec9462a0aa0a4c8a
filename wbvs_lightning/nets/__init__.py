"""Pure ``nn.Module``s: feature extractor ``f``, feature transformers ``h``, the RPR and
absolute-pose regressors."""

from .absolute import AbsolutePoseRegressor
from .extractor import BACKBONES, FeatureExtractor
from .rpr import RelativePoseRegressor
from .transformer import FeatureTransformer, GroupTransformer, MLPTransformer

__all__ = [
    "AbsolutePoseRegressor",
    "BACKBONES",
    "FeatureExtractor",
    "FeatureTransformer",
    "GroupTransformer",
    "MLPTransformer",
    "RelativePoseRegressor",
]

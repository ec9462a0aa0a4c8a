"""Pure ``nn.Module``s: feature extractor ``f``, feature transformers ``h``, RPR regressor."""

from .extractor import FeatureExtractor
from .rpr import RelativePoseRegressor
from .transformer import FeatureTransformer, GroupTransformer, MLPTransformer

__all__ = [
    "FeatureExtractor",
    "FeatureTransformer",
    "GroupTransformer",
    "MLPTransformer",
    "RelativePoseRegressor",
]

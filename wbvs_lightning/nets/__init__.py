"""Pure ``nn.Module``s: feature extractor ``f``, feature transformers ``h``, the RPR and
absolute-pose regressors, the segmenter."""

from .absolute import AbsolutePoseRegressor
from .extractor import FeatureExtractor, backbones
from .rpr import RelativePoseRegressor
from .segmenter import Segmenter, UNet
from .transformer import FeatureTransformer, GroupTransformer, MLPTransformer

__all__ = [
    "AbsolutePoseRegressor",
    "backbones",
    "FeatureExtractor",
    "FeatureTransformer",
    "GroupTransformer",
    "MLPTransformer",
    "RelativePoseRegressor",
    "Segmenter",
    "UNet",
]

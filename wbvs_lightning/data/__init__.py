"""Image pairs: pair construction, view sources (online rendering, view bank), DataModule."""

from ..recipe import PairConfig
from .datamodule import EpochSampler, PairDataModule, PairDataset
from .pairs import views_to_pair
from .sources import OnlineSource, ViewBank

__all__ = [
    "EpochSampler",
    "OnlineSource",
    "PairConfig",
    "PairDataModule",
    "PairDataset",
    "ViewBank",
    "views_to_pair",
]

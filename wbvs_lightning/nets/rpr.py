"""Relative pose regression head (RPR, after Bateux et al. 2018): the Siamese backbone's two
features, concatenated, regressed to the 7-vector ``p``."""

import torch
from torch import Tensor, nn

from ..geometry import quaternion_canonical
from .heads import three_layer_mlp


class RelativePoseRegressor(nn.Module):
    """``(f_src, f_tar) -> p``: translation and a canonical unit quaternion ``(w, x, y, z)``."""

    def __init__(self, feature_dim: int, hidden_dim: int = 256) -> None:
        super().__init__()
        self.net = three_layer_mlp(2 * feature_dim, hidden_dim, 7)
        with torch.no_grad():  # start at the identity rotation
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.copy_(torch.tensor([0, 0, 0, 1.0, 0, 0, 0]))

    def forward(self, features_src: Tensor, features_tar: Tensor) -> Tensor:
        out = self.net(torch.cat([features_src, features_tar], dim=-1))
        return torch.cat([out[:, :3], quaternion_canonical(out[:, 3:])], dim=-1)

"""Absolute pose regression head: one image's features to its camera pose in the object frame
(the supervised, 3-D-labelled kind of baseline that PoseCNN is in the paper's Table I)."""

from torch import Tensor, nn

from ..geometry import rotation_6d_to_matrix
from .heads import three_layer_mlp


class AbsolutePoseRegressor(nn.Module):
    """``f -> (R_obj_cam (B, 3, 3), t_obj_cam (B, 3))``: the rotation through the continuous
    6-D representation (``geometry.rotation_6d_to_matrix``), the translation in metres."""

    def __init__(self, feature_dim: int, hidden_dim: int = 256) -> None:
        super().__init__()
        self.net = three_layer_mlp(feature_dim, hidden_dim, 9)

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        out = self.net(features)
        return rotation_6d_to_matrix(out[:, :6]), out[:, 6:]

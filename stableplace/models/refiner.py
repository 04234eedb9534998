"""R, the placement refiner (paper Sec. III-B).

PointNet++ with set abstraction and feature propagation gives every point a feature;
fully connected layers with batch norm and ReLU reduce it to v_i^d, read as v_R − p_i
(the vector from the point to the auxiliary plane's foot point v_R). v_R is the mean of
p_i + v_i^d (see :func:`stableplace.models.losses.refined_plane_vector`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from stableplace.models.pointnet2 import PointNet2Config, PointNet2PerPoint, shared_mlp_1d


@dataclass(frozen=True)
class RefinerConfig:
    pointnet: PointNet2Config = field(default_factory=PointNet2Config.cpu)
    head_mlp: tuple[int, ...] = (64, 32)

    @classmethod
    def cpu(cls) -> RefinerConfig:
        return cls()

    @classmethod
    def paper(cls) -> RefinerConfig:
        return cls(PointNet2Config.paper(), (128, 64))


class PlacementRefiner(nn.Module):
    """(B, N, 3) normalised cloud in a generated orientation → (B, N, 3) offsets v_i^d."""

    def __init__(self, config: RefinerConfig | None = None):
        super().__init__()
        self.config = config or RefinerConfig()
        self.backbone = PointNet2PerPoint(0, self.config.pointnet)
        widths = self.config.head_mlp
        self.head = nn.Sequential(shared_mlp_1d(self.backbone.out_channels, widths),
                                  nn.Conv1d(widths[-1], 3, kernel_size=1))

    def forward(self, points: torch.Tensor, rigid: bool = False) -> torch.Tensor:
        """``rigid``: the batch items are rigid motions of one cloud, as G's orientations of
        the observed cloud are (:meth:`PointNet2PerPoint.forward`)."""
        features = self.backbone(points, rigid=rigid)           # (B, N, F)
        return self.head(features.transpose(1, 2)).transpose(1, 2)

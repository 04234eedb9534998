"""G, the orientation generator (paper Sec. III-A).

PointNet++ encodes the input cloud into F_P; a shared MLP (1×1 convolutions, the paper's
"CNN") encodes K Gaussian noise vectors into F_N; [F_P, F_N] → another shared MLP → K
rotations in the continuous 6D representation of Zhou et al. (2019). The noise keeps the
K outputs from collapsing onto one orientation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from stableplace.geometry.so3_torch import sixd_to_matrix
from stableplace.models.pointnet2 import PointNet2Config, PointNet2Encoder, shared_mlp_1d


@dataclass(frozen=True)
class GeneratorConfig:
    pointnet: PointNet2Config = field(default_factory=PointNet2Config.cpu)
    noise_dim: int = 32
    noise_mlp: tuple[int, ...] = (64, 128)
    head_mlp: tuple[int, ...] = (256, 128)

    @classmethod
    def cpu(cls) -> GeneratorConfig:
        return cls()

    @classmethod
    def paper(cls) -> GeneratorConfig:
        return cls(PointNet2Config.paper(), 64, (128, 256), (512, 256, 128))


class OrientationGenerator(nn.Module):
    """(B, N, 3) normalised cloud and (B, K, noise_dim) noises → (B, K, 3, 3) rotations."""

    def __init__(self, config: GeneratorConfig | None = None):
        super().__init__()
        self.config = config or GeneratorConfig()
        self.encoder = PointNet2Encoder(0, self.config.pointnet)
        self.noise_encoder = shared_mlp_1d(self.config.noise_dim, self.config.noise_mlp)
        widths = self.config.head_mlp
        joined = self.encoder.out_channels + self.config.noise_mlp[-1]
        self.head = nn.Sequential(shared_mlp_1d(joined, widths),
                                  nn.Conv1d(widths[-1], 6, kernel_size=1))

    def sample_noise(self, batch: int, count: int, generator: torch.Generator | None = None,
                     device=None) -> torch.Tensor:
        return torch.randn(batch, count, self.config.noise_dim, generator=generator,
                           device=device)

    def forward(self, points: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        cloud_feature = self.encoder(points)                                    # (B, F)
        noise_feature = self.noise_encoder(noise.transpose(1, 2))               # (B, C, K)
        tiled = cloud_feature[:, :, None].expand(-1, -1, noise.shape[1])
        sixd = self.head(torch.cat([tiled, noise_feature], dim=1)).transpose(1, 2)
        return sixd_to_matrix(sixd)

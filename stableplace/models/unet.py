"""A small 2D U-Net (Ronneberger et al. 2015) for feature-plane inpainting.

GIGA (Jiang et al. 2021) and convolutional occupancy networks (Peng et al. 2020) scatter
point features onto axis-aligned planes, which leaves most cells empty; a U-Net per plane
then spreads ("inpaints") features into the empty cells and mixes them over the plane. This
one follows their layout: per level two 3×3 conv + BN + ReLU layers, 2×2 max-pool on the
way down, 2×2 transposed convolution on the way up, skip connections joined by
concatenation, and a final 1×1 convolution back to the input's channels, so the planes
keep their shape ``(B, C, H, W)``.

All convolutions are padded, so the output has the input's H × W exactly; that needs H and
W divisible by 2^(depth - 1) (e.g. 32, 40 or 64 with depth 3 or 4), which is checked.
"""

from __future__ import annotations

import torch
from torch import nn


def double_conv(in_channels: int, out_channels: int) -> nn.Sequential:
    """Two padded 3×3 conv + BN + ReLU layers: (B, in, H, W) -> (B, out, H, W)."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """U-Net with ``channels`` in and out.

    Args:
        channels: channels C of the input and of the output.
        depth: resolution levels, >= 1; there are depth - 1 poolings.
        base_channels: channels of the finest level; level l has base_channels × 2^l.

    ``(B, C, H, W) -> (B, C, H, W)`` with H and W multiples of :attr:`divisor`.
    """

    def __init__(self, channels: int, depth: int = 3, base_channels: int = 32) -> None:
        super().__init__()
        if channels < 1 or depth < 1 or base_channels < 1:
            raise ValueError("channels, depth and base_channels must be positive")
        self.channels = channels
        self.depth = depth
        widths = [base_channels * 2**level for level in range(depth)]
        inputs = [channels] + widths[:-1]
        self.encoders = nn.ModuleList(double_conv(i, o) for i, o in zip(inputs, widths))
        self.pool = nn.MaxPool2d(2)
        # Coarsest first, in the order the decoder runs.
        self.upsamplers = nn.ModuleList(
            nn.ConvTranspose2d(widths[level + 1], widths[level], 2, stride=2)
            for level in reversed(range(depth - 1))
        )
        self.decoders = nn.ModuleList(
            double_conv(2 * widths[level], widths[level]) for level in reversed(range(depth - 1))
        )
        self.head = nn.Conv2d(widths[0], channels, 1)

    @property
    def divisor(self) -> int:
        """H and W must be multiples of this for the skip connections to line up."""
        return 2 ** (self.depth - 1)

    def forward(self, planes: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W)."""
        self._check_input(planes)
        skips: list[torch.Tensor] = []
        x = planes
        for level, encoder in enumerate(self.encoders):
            if level > 0:
                x = self.pool(x)
            x = encoder(x)
            skips.append(x)
        x = skips.pop()
        for upsample, decoder in zip(self.upsamplers, self.decoders):
            x = decoder(torch.cat([skips.pop(), upsample(x)], dim=1))
        return self.head(x)

    def _check_input(self, planes: torch.Tensor) -> None:
        if planes.dim() != 4 or planes.shape[1] != self.channels:
            raise ValueError(
                f"expected (B, {self.channels}, H, W) planes, got {tuple(planes.shape)}"
            )
        height, width = planes.shape[-2:]
        if height % self.divisor or width % self.divisor:
            raise ValueError(
                f"a depth-{self.depth} U-Net needs H and W divisible by {self.divisor}, "
                f"got {height}x{width}"
            )

"""ResNet-18 (He et al. 2016) for small feature images, written from scratch.

The discriminator feeds it the concatenated xy / xz / yz feature planes, images of a few
dozen pixels a side (32 or 40) with tens of channels, not 224×224 RGB photographs. The
ImageNet stem (7×7 convolution with stride 2, then a 3×3 max-pool) would shrink a 32×32
plane to 8×8 before the first residual stage and throw away exactly the fine contact
geometry the classifier needs, so the stem here is a single 3×3 convolution with stride 1
and no max-pool, as in the CIFAR variants of the paper. The four stages then run at
H, H/2, H/4 and H/8 (32 → 4 for a 32×32 plane) before global average pooling.

Shapes are channel-first: input ``(B, C, H, W)``, output ``(B, num_outputs)``.
"""

from __future__ import annotations

import torch
from torch import nn

#: Residual blocks per stage of ResNet-18.
RESNET18_BLOCKS = (2, 2, 2, 2)


def conv3x3(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    """3×3 convolution with padding 1; no bias, as a batch norm always follows."""
    return nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """Two 3×3 conv + BN layers with an identity (or 1×1 projection) shortcut.

    Args:
        in_channels: channels of the input.
        out_channels: channels of the output.
        stride: stride of the first convolution; 2 halves H and W.

    ``(B, in_channels, H, W) -> (B, out_channels, ceil(H / stride), ceil(W / stride))``.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = conv3x3(in_channels, out_channels, stride)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = conv3x3(out_channels, out_channels)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            # Projection shortcut ("option B" of the paper) where the shapes change.
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = self.bn2(self.conv2(self.relu(self.bn1(self.conv1(x)))))
        return self.relu(residual + self.shortcut(x))


class ResNet18(nn.Module):
    """ResNet-18 classifier: 3×3 stem, four stages of BasicBlocks, global average pool, Linear.

    Args:
        in_channels: channels C of the input images.
        num_outputs: size of the output (2 logits for the discriminator).
        width: channels of the stem and first stage; stages use width × (1, 2, 4, 8).
            64 is the original; the cpu preset uses a narrower net.
        blocks: residual blocks per stage, (2, 2, 2, 2) for ResNet-18.

    ``(B, in_channels, H, W) -> (B, num_outputs)``; any H, W >= 1 work (the pool is global),
    H = W = 32 or 40 are the intended sizes.
    """

    def __init__(
        self,
        in_channels: int,
        num_outputs: int = 2,
        width: int = 64,
        blocks: tuple[int, ...] = RESNET18_BLOCKS,
    ) -> None:
        super().__init__()
        if in_channels < 1 or num_outputs < 1 or width < 1:
            raise ValueError("in_channels, num_outputs and width must be positive")
        self.in_channels = in_channels
        self.stem = nn.Sequential(
            conv3x3(in_channels, width), nn.BatchNorm2d(width), nn.ReLU(inplace=True)
        )
        stages: list[nn.Module] = []
        channels = width
        for index, count in enumerate(blocks):
            out_channels = width * 2**index
            # The first stage keeps the resolution (no max-pool before it, see module docs).
            stride = 1 if index == 0 else 2
            stages.append(_stage(channels, out_channels, count, stride))
            channels = out_channels
        self.stages = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(channels, num_outputs)
        _init_weights(self)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, num_outputs) logits."""
        if images.dim() != 4 or images.shape[1] != self.in_channels:
            raise ValueError(
                f"expected (B, {self.in_channels}, H, W) images, got {tuple(images.shape)}"
            )
        features = self.stages(self.stem(images))
        return self.fc(self.pool(features).flatten(1))


def _stage(in_channels: int, out_channels: int, count: int, stride: int) -> nn.Sequential:
    """``count`` BasicBlocks; only the first one changes channels and resolution."""
    layers = [BasicBlock(in_channels, out_channels, stride)]
    layers += [BasicBlock(out_channels, out_channels) for _ in range(count - 1)]
    return nn.Sequential(*layers)


def _init_weights(network: nn.Module) -> None:
    """He initialisation for convolutions, unit-scale batch norms (as the reference code)."""
    for module in network.modules():
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(module, nn.BatchNorm2d):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

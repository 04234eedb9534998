"""Placement discriminator D (paper Sec. III-C) and its PointNet++ baseline D_PN2.

Input of both: a placed cloud from :func:`stableplace.dataset.samples.placed_input`,
``(B, N, 4)``: x, y, z normalised (object centroid over the xy origin, table at z = 0, all
divided by the object's radius, so the object lies within [-1, 1]² × [0, 2] and the table
grid, which extends the footprint by 20 % of its size, within about [-1.4, 1.4]² × {0})
and an indicator channel, 1 for object points and 0 for table points. Output: ``(B, 2)``
logits, class 1 = stable; :func:`stability_score` turns them into s_D.

:class:`PlacementDiscriminator` ("ours"): one PointNet++ set-abstraction level gives a
feature per centroid; the features are scatter-averaged onto three axis-aligned feature
planes (xy, xz, yz, as in GIGA / convolutional occupancy networks); a U-Net per plane
inpaints them; the three planes are concatenated along channels and a ResNet-18 maps them
to two logits. :class:`PointNet2Discriminator` ("pn2") is the paper's baseline, a plain
multi-level PointNet++ classifier.

Plane layout (as in convolutional occupancy networks): the plane named "ab" has axis a
along its width W (columns) and axis b along its height H (rows), so the xy plane's cell
``[row, col]`` holds the points with y in row ``row`` and x in column ``col``; the xz and
yz planes have z along the rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import torch
from torch import nn

from stableplace.models.pointnet2 import (
    PointNet2Config,
    PointNet2Encoder,
    SetAbstraction,
    SetAbstractionSpec,
)
from stableplace.models.resnet import ResNet18
from stableplace.models.unet import UNet

#: Classes of the discriminator's output; index 1 is "stable".
NUM_CLASSES = 2
STABLE_CLASS = 1
#: The three feature planes, in the order :func:`project_to_planes` returns them, each as
#: (name, axis along W, axis along H).
PLANES = (("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))
#: Bounds of the normalised coordinates covered by the planes, ((x0, x1), (y0, y1), (z0, z1)).
Bounds = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
#: x, y in [-1.2, 1.2] covers the object ([-1, 1]) and the table next to it; table points
#: farther out (the grid reaches about ±1.4) are clamped into the border cells, which only
#: tells the net "more table out there". z in [-0.1, 2.3] covers the object ([0, 2]) with
#: the same 2.4 span as x and y, so the cells are cubes, and keeps the table (z = 0) off the
#: lowest cell row, which then holds only points that sink below the table (noise, or a
#: placement that penetrates it).
DEFAULT_BOUNDS: Bounds = ((-1.2, 1.2), (-1.2, 1.2), (-0.1, 2.3))


@dataclass(frozen=True)
class DiscriminatorConfig:
    """Sizes of both discriminator variants.

    Attributes:
        set_abstraction: the single set-abstraction level of "ours"; its last MLP width is
            the channel count C of each feature plane.
        resolution: cells per side of each feature plane (H = W).
        bounds: normalised coordinates covered by the planes; points outside are clamped
            into the border cells.
        unet_depth: resolution levels of each plane's U-Net (depth - 1 poolings).
        unet_channels: channels of the U-Net's finest level.
        resnet_width: channels of the ResNet-18 stem (64 in the original).
        pointnet2: sizes of the baseline's PointNet++ encoder ("pn2").
        pn2_head: hidden widths of the baseline's MLP head.
        pn2_dropout: dropout after each hidden layer of the head (PointNet++ uses 0.5).
    """

    # cpu sizes. 16 neighbours, not PointNet++'s 32: grouping is the costliest step on a CPU
    # (32 cost about 25 % more for the whole forward+backward), and a ball of radius 0.25
    # holds some 10-40 points of a 1024-point normalised cloud (9 on the 16×16 table grid,
    # ~36 on a flat box), so 16 of them (the first in index order, as in the original) are
    # still a fair sample of the neighbourhood.
    set_abstraction: SetAbstractionSpec = SetAbstractionSpec(256, 0.25, 16, (32, 32, 32))
    resolution: int = 32
    bounds: Bounds = DEFAULT_BOUNDS
    unet_depth: int = 3
    unet_channels: int = 16
    resnet_width: int = 16
    pointnet2: PointNet2Config = field(default_factory=PointNet2Config.cpu)
    pn2_head: tuple[int, ...] = (128, 64)
    pn2_dropout: float = 0.5

    def __post_init__(self) -> None:
        if self.set_abstraction.group_all:
            raise ValueError(
                "the discriminator's set abstraction must sample centroids, not group all"
            )
        divisor = 2 ** (self.unet_depth - 1)
        if self.resolution < 1 or self.resolution % divisor:
            raise ValueError(
                f"resolution {self.resolution} must be a positive multiple of {divisor} "
                f"for a depth-{self.unet_depth} U-Net"
            )
        if len(self.bounds) != 3 or any(low >= high for low, high in self.bounds):
            raise ValueError(
                f"bounds must be three (low, high) pairs with low < high, got {self.bounds}"
            )
        if not 0.0 <= self.pn2_dropout < 1.0:
            raise ValueError(f"pn2_dropout must lie in [0, 1), got {self.pn2_dropout}")

    @property
    def plane_channels(self) -> int:
        """Channels C of each feature plane (the set abstraction's output)."""
        return self.set_abstraction.mlp[-1]

    @classmethod
    def cpu(cls) -> DiscriminatorConfig:
        """Small nets that train on two CPU cores (B=16, 1280 points: see the benchmark)."""
        return cls()

    @classmethod
    def paper(cls) -> DiscriminatorConfig:
        """GPU sizes. The paper prints none; these are its sources' own.

        Set abstraction: the first level of PointNet++ SSG (512 centroids, r = 0.2, 32
        neighbours, widths 64-64-128). Planes: GIGA's 40×40 with a depth-4, 32-channel
        U-Net. ResNet-18 at its original width 64. Baseline: PointNet++ SSG with its
        512-256 classification head.
        """
        return cls(
            set_abstraction=SetAbstractionSpec(512, 0.2, 32, (64, 64, 128)),
            resolution=40,
            unet_depth=4,
            unet_channels=32,
            resnet_width=64,
            pointnet2=PointNet2Config.paper(),
            pn2_head=(512, 256),
            pn2_dropout=0.5,
        )


def stability_score(logits: torch.Tensor) -> torch.Tensor:
    """s_D: softmax probability of the stable class, (B, 2) logits -> (B,) in [0, 1]."""
    return logits.softmax(dim=-1)[..., STABLE_CLASS]


def _cell_indices(xyz: torch.Tensor, resolution: int, bounds: Bounds) -> torch.Tensor:
    """(B, S, 3) coordinates -> (B, S, 3) long cell indices per axis, clamped to [0, resolution)."""
    low = xyz.new_tensor([b[0] for b in bounds])
    span = xyz.new_tensor([b[1] - b[0] for b in bounds])
    cells = torch.floor((xyz - low) / span * resolution).long()
    return cells.clamp_(0, resolution - 1)


def _scatter_mean_plane(
    features: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, resolution: int
) -> torch.Tensor:
    """Mean of the (B, S, C) features falling in each cell -> (B, C, H, W); empty cells 0."""
    batch, count, channels = features.shape
    cells = resolution * resolution
    # One flat cell index over the whole batch, so one index_add covers every item.
    offsets = torch.arange(batch, device=features.device)[:, None] * cells
    flat = (offsets + rows * resolution + cols).reshape(-1)
    sums = features.new_zeros(batch * cells, channels)
    sums = sums.index_add(0, flat, features.reshape(-1, channels))
    counts = features.new_zeros(batch * cells).index_add(0, flat, features.new_ones(batch * count))
    means = sums / counts.clamp(min=1)[:, None]
    return means.reshape(batch, resolution, resolution, channels).permute(0, 3, 1, 2)


def project_to_planes(
    xyz: torch.Tensor, features: torch.Tensor, resolution: int, bounds: Bounds = DEFAULT_BOUNDS
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Scatter-mean point features onto the xy, xz and yz feature planes.

    Args:
        xyz: (B, S, 3) point coordinates.
        features: (B, S, C) their features.
        resolution: cells per side H = W.
        bounds: coordinates covered, ((x0, x1), (y0, y1), (z0, z1)); cell i of an axis holds
            [low + i·span/H, low + (i+1)·span/H); points outside land in the border cells.

    Returns:
        (xy, xz, yz) planes, each (B, C, H, W): the mean feature of the points in each cell,
        0 where no point falls. Differentiable with respect to ``features``.
    """
    if xyz.dim() != 3 or xyz.shape[-1] != 3:
        raise ValueError(f"xyz must have shape (B, S, 3), got {tuple(xyz.shape)}")
    if features.dim() != 3 or features.shape[:2] != xyz.shape[:2]:
        raise ValueError(
            f"features must have shape {(*xyz.shape[:2], 'C')}, got {tuple(features.shape)}"
        )
    cells = _cell_indices(xyz, resolution, bounds)
    planes = [
        _scatter_mean_plane(features, cells[..., row], cells[..., col], resolution)
        for _, col, row in PLANES
    ]
    return planes[0], planes[1], planes[2]


def _project_to_planes_naive(
    xyz: torch.Tensor, features: torch.Tensor, resolution: int, bounds: Bounds = DEFAULT_BOUNDS
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loop version of :func:`project_to_planes` (tests only)."""
    batch, count, channels = features.shape
    planes = []
    for _, col_axis, row_axis in PLANES:
        sums = torch.zeros(batch, channels, resolution, resolution, dtype=features.dtype)
        counts = [[[0] * resolution for _ in range(resolution)] for _ in range(batch)]
        for b in range(batch):
            for s in range(count):
                point = xyz[b, s].tolist()
                row = _cell_naive(point[row_axis], bounds[row_axis], resolution)
                col = _cell_naive(point[col_axis], bounds[col_axis], resolution)
                sums[b, :, row, col] += features[b, s]
                counts[b][row][col] += 1
        for b in range(batch):
            for row in range(resolution):
                for col in range(resolution):
                    if counts[b][row][col]:
                        sums[b, :, row, col] /= counts[b][row][col]
        planes.append(sums)
    return planes[0], planes[1], planes[2]


def _cell_naive(value: float, bound: tuple[float, float], resolution: int) -> int:
    low, high = bound
    cell = int((value - low) / (high - low) * resolution // 1)
    return min(max(cell, 0), resolution - 1)


def _split_points(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, 4) placed cloud -> (B, N, 3) xyz and (B, N, 1) object indicator."""
    if points.dim() != 3 or points.shape[-1] != 4:
        raise ValueError(
            f"points must have shape (B, N, 4) (xyz + indicator), got {tuple(points.shape)}"
        )
    return points[..., :3].contiguous(), points[..., 3:].contiguous()


class PlacementDiscriminator(nn.Module):
    """D of the paper: set abstraction -> three feature planes -> U-Nets -> ResNet-18 -> 2 logits.

    Args:
        config: sizes; default :meth:`DiscriminatorConfig.cpu`.
    """

    def __init__(self, config: DiscriminatorConfig | None = None) -> None:
        super().__init__()
        config = DiscriminatorConfig.cpu() if config is None else config
        self.config = config
        spec = config.set_abstraction
        # in_channels = 1: the object/table indicator is the only feature besides xyz.
        self.encoder = SetAbstraction(spec.npoint, spec.radius, spec.nsample, 1, spec.mlp)
        channels = config.plane_channels
        self.unets = nn.ModuleDict(
            {name: UNet(channels, config.unet_depth, config.unet_channels) for name, _, _ in PLANES}
        )
        self.classifier = ResNet18(len(PLANES) * channels, NUM_CLASSES, config.resnet_width)

    def feature_planes(
        self, points: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, N, 4) placed cloud -> (xy, xz, yz) raw planes (B, C, H, W), before the U-Nets."""
        xyz, indicator = _split_points(points)
        centroids, features = self.encoder(xyz, indicator, generator)
        return project_to_planes(centroids, features, self.config.resolution, self.config.bounds)

    def forward(
        self, points: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(B, N, 4) placed cloud -> (B, 2) logits, class 1 = stable.

        ``generator`` gives farthest point sampling a random start per item (training);
        without it the start is point 0 and the output is deterministic.
        """
        planes = self.feature_planes(points, generator)
        inpainted = [self.unets[name](plane) for (name, _, _), plane in zip(PLANES, planes)]
        return self.classifier(torch.cat(inpainted, dim=1))

    @staticmethod
    def score(logits: torch.Tensor) -> torch.Tensor:
        """s_D from (B, 2) logits: (B,) probability of "stable"."""
        return stability_score(logits)


def _mlp_head(in_channels: int, hidden: tuple[int, ...], dropout: float) -> nn.Sequential:
    """PointNet++ classifier head: (Linear, BN, ReLU, Dropout) per hidden width, then Linear."""
    layers: list[nn.Module] = []
    for width in hidden:
        # No bias: the batch norm that follows would subtract it again.
        layers += [nn.Linear(in_channels, width, bias=False), nn.BatchNorm1d(width), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        in_channels = width
    layers.append(nn.Linear(in_channels, NUM_CLASSES))
    return nn.Sequential(*layers)


class PointNet2Discriminator(nn.Module):
    """D_PN2, the paper's baseline: multi-level PointNet++ encoder + MLP head -> 2 logits.

    Args:
        config: sizes (``pointnet2``, ``pn2_head``, ``pn2_dropout``); default
            :meth:`DiscriminatorConfig.cpu`.
    """

    def __init__(self, config: DiscriminatorConfig | None = None) -> None:
        super().__init__()
        config = DiscriminatorConfig.cpu() if config is None else config
        self.config = config
        self.encoder = PointNet2Encoder(in_channels=1, config=config.pointnet2)
        self.head = _mlp_head(self.encoder.out_channels, config.pn2_head, config.pn2_dropout)

    def forward(
        self, points: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(B, N, 4) placed cloud -> (B, 2) logits, class 1 = stable."""
        xyz, indicator = _split_points(points)
        return self.head(self.encoder(xyz, indicator, generator))

    @staticmethod
    def score(logits: torch.Tensor) -> torch.Tensor:
        """s_D from (B, 2) logits: (B,) probability of "stable"."""
        return stability_score(logits)


#: Variant name -> network class, for :func:`build_discriminator`.
DISCRIMINATORS = MappingProxyType({"ours": PlacementDiscriminator, "pn2": PointNet2Discriminator})


def build_discriminator(variant: str, config: DiscriminatorConfig | None = None) -> nn.Module:
    """The discriminator of a variant: "ours" (feature planes) or "pn2" (PointNet++ baseline)."""
    if variant not in DISCRIMINATORS:
        known = ", ".join(sorted(DISCRIMINATORS))
        raise ValueError(f"unknown discriminator variant {variant!r}; known: {known}")
    return DISCRIMINATORS[variant](config)

"""PointNet++ (Qi et al. 2017) modules: set abstraction, feature propagation, two networks.

The modules take channel-last tensors, points ``(B, N, 3)`` and features ``(B, N, C)``, and
return channel-last tensors; internally the shared MLPs are 1x1 convolutions on
channel-first views, as in the original code. Radii are in the units of the input cloud:
the presets' radii (0.2, 0.4) are the original ones, chosen for clouds centred and scaled
into the unit sphere, so callers should normalise clouds that way first.

:class:`PointNet2Encoder` maps a cloud to one feature vector (classification-style SSG);
:class:`PointNet2PerPoint` maps it to a feature vector per input point, in input order
(part-segmentation-style SSG). Both are sized by a :class:`PointNet2Config`, with two
presets: :meth:`PointNet2Config.cpu` and :meth:`PointNet2Config.paper`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from stableplace.models.pointwise import PointwiseMLP
from stableplace.models.ops import (
    ball_query,
    farthest_point_sample,
    gather_points,
    group_points,
    inverse_distance_weights,
    three_interpolate,
    three_nn,
)


def shared_mlp_2d(in_channels: int, widths: tuple[int, ...] | list[int]) -> nn.Sequential:
    """1x1 Conv2d + BatchNorm2d + ReLU per width, applied to (B, C, S, K) tensors."""
    layers: list[nn.Module] = []
    for width in widths:
        # No conv bias: the batch norm that follows would subtract it again.
        layers += [nn.Conv2d(in_channels, width, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU()]
        in_channels = width
    return nn.Sequential(*layers)


def shared_mlp_1d(in_channels: int, widths: tuple[int, ...] | list[int]) -> nn.Sequential:
    """1x1 Conv1d + BatchNorm1d + ReLU per width, applied to (B, C, N) tensors."""
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Conv1d(in_channels, width, 1, bias=False), nn.BatchNorm1d(width), nn.ReLU()]
        in_channels = width
    return nn.Sequential(*layers)


def _check_features(
    features: torch.Tensor | None, xyz: torch.Tensor, channels: int, name: str
) -> None:
    expected = (*xyz.shape[:2], channels)
    if channels == 0 and features is None:
        return
    if features is None or tuple(features.shape) != expected:
        got = None if features is None else tuple(features.shape)
        raise ValueError(f"{name} must have shape {expected}, got {got}")


class SetAbstraction(nn.Module):
    """Sample centroids, group their neighbourhoods, encode each group with a PointNet.

    Args:
        npoint: centroids picked by farthest point sampling (S); ignored with ``group_all``.
        radius: ball-query radius; ignored with ``group_all``.
        nsample: neighbours per centroid (K); ignored with ``group_all``.
        in_channels: feature channels C of the input points, 0 for none. The MLP sees
            C + 3 channels: the neighbour's offset from its centroid, then its features.
        mlp: widths of the shared MLP; the output has ``mlp[-1]`` channels.
        group_all: pool the whole cloud into one group whose centroid is the origin, as the
            original's last level does (offsets are then the absolute coordinates).
    """

    def __init__(
        self,
        npoint: int | None,
        radius: float | None,
        nsample: int | None,
        in_channels: int,
        mlp: list[int] | tuple[int, ...],
        group_all: bool = False,
    ) -> None:
        super().__init__()
        if not mlp:
            raise ValueError("mlp needs at least one layer")
        if not group_all and (npoint is None or radius is None or nsample is None):
            raise ValueError("npoint, radius and nsample are required unless group_all")
        self.npoint, self.radius, self.nsample = npoint, radius, nsample
        self.in_channels = in_channels
        self.group_all = group_all
        self.out_channels = mlp[-1]
        self.mlp = shared_mlp_2d(in_channels + 3, mlp)
        #: Batch items grouped and encoded at a time (None: all at once). Prediction copies
        #: set it (:mod:`stableplace.models.inference`): the grouped neighbourhoods are the
        #: largest tensors of a pass, and in chunks that stay in the CPU's caches they cost
        #: less, while sampling still runs over the whole batch in one loop.
        self.group_chunk: int | None = None

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        rigid: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3) points, (B, N, C) features or None -> (B, S, 3) centroids, (B, S, C') features.

        ``generator`` gives farthest point sampling a random start per batch item; without it
        the start is point 0 and the output is deterministic. ``rigid``: the batch items are
        rigid motions of one cloud (see :meth:`PointNet2PerPoint.forward`).
        """
        _check_features(features, xyz, self.in_channels, "features")
        if self.group_all:
            new_xyz, grouped = self._group_all(xyz, features)
            return new_xyz, self._encode(grouped)
        if rigid and generator is not None:
            raise ValueError("rigid batches share item 0's samples: give no generator")
        # Sampling and balls depend on distances alone, which a rigid motion keeps.
        centroid_idx = farthest_point_sample(xyz[:1] if rigid else xyz, self.npoint,
                                             generator=generator)
        new_xyz = gather_points(xyz, centroid_idx.expand(len(xyz), -1))
        step = self.group_chunk or len(xyz)
        encoded = [self._encode(self._group_balls(
                       xyz[i:i + step], None if features is None else features[i:i + step],
                       new_xyz[i:i + step], rigid))
                   for i in range(0, len(xyz), step)]
        return new_xyz, encoded[0] if len(encoded) == 1 else torch.cat(encoded)

    def _encode(self, grouped: torch.Tensor) -> torch.Tensor:
        """The shared MLP on every neighbour, then the maximum over the neighbours:
        (B, S, K, 3 + C) → (B, S, C')."""
        if isinstance(self.mlp, PointwiseMLP):   # a prediction copy (models.inference)
            return self.mlp.max_over(grouped, dim=2)
        # The permuted view is already channels-last in memory, which the 1x1 convolutions
        # take as it is; making it contiguous measured slower.
        encoded = self.mlp(grouped.permute(0, 3, 1, 2))  # (B, C', S, K)
        # max, not amax: its backward routes the gradient by the argmax index, while amax's
        # splits it among ties through several full-size temporaries, several times slower.
        return encoded.max(dim=-1).values.transpose(1, 2)

    def _group_balls(
        self, xyz: torch.Tensor, features: torch.Tensor | None, new_xyz: torch.Tensor,
        rigid: bool = False
    ) -> torch.Tensor:
        """Grouped offsets + features (B, S, K, 3 + C) of the balls around ``new_xyz``."""
        sampled = 1 if rigid else len(xyz)
        neighbour_idx = ball_query(self.radius, self.nsample, xyz[:sampled], new_xyz[:sampled])
        neighbour_idx = neighbour_idx.expand(len(xyz), -1, -1)
        # Offsets are not divided by the radius: the original leaves them unnormalised.
        grouped = group_points(xyz, neighbour_idx) - new_xyz[:, :, None, :]
        if features is not None:
            grouped = torch.cat([grouped, group_points(features, neighbour_idx)], dim=-1)
        return grouped

    @staticmethod
    def _group_all(
        xyz: torch.Tensor, features: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Origin centroid (B, 1, 3) and all points as one group (B, 1, N, 3 + C)."""
        grouped = xyz if features is None else torch.cat([xyz, features], dim=-1)
        return xyz.new_zeros(xyz.shape[0], 1, 3), grouped[:, None]


class FeaturePropagation(nn.Module):
    """Interpolate coarse features to fine points, join the skip features, apply a shared MLP.

    Args:
        in_channels: coarse channels + fine skip channels (the concatenation the MLP sees).
        mlp: widths of the shared MLP; the output has ``mlp[-1]`` channels.
    """

    def __init__(self, in_channels: int, mlp: list[int] | tuple[int, ...]) -> None:
        super().__init__()
        if not mlp:
            raise ValueError("mlp needs at least one layer")
        self.in_channels = in_channels
        self.out_channels = mlp[-1]
        self.mlp = shared_mlp_1d(in_channels, mlp)

    def forward(
        self,
        xyz_fine: torch.Tensor,
        xyz_coarse: torch.Tensor,
        features_fine: torch.Tensor | None,
        features_coarse: torch.Tensor,
        rigid: bool = False,
    ) -> torch.Tensor:
        """(B, n, 3), (B, m, 3), (B, n, C1) or None, (B, m, C2) -> (B, n, C').

        ``rigid``: the batch items are rigid motions of one cloud, so item 0's neighbours
        and weights serve all of them (:meth:`PointNet2PerPoint.forward`)."""
        if rigid:
            dist, idx = three_nn(xyz_fine[:1], xyz_coarse[:1])
            dist, idx = (t.expand(len(xyz_fine), -1, -1) for t in (dist, idx))
        else:
            dist, idx = three_nn(xyz_fine, xyz_coarse)
        joined = three_interpolate(features_coarse, idx, inverse_distance_weights(dist))
        if features_fine is not None:
            joined = torch.cat([joined, features_fine], dim=-1)
        if joined.shape[-1] != self.in_channels:
            raise ValueError(
                f"expected {self.in_channels} channels after the skip join, got {joined.shape[-1]}"
            )
        return self.mlp(joined.transpose(1, 2)).transpose(1, 2)


@dataclass(frozen=True)
class SetAbstractionSpec:
    """One set-abstraction level; ``npoint=None`` groups the whole cloud (last level only)."""

    npoint: int | None
    radius: float | None
    nsample: int | None
    mlp: tuple[int, ...]

    @property
    def group_all(self) -> bool:
        return self.npoint is None


@dataclass(frozen=True)
class PointNet2Config:
    """Sizes of a PointNet++ network.

    Attributes:
        set_abstractions: the levels, finest first.
        feature_propagations: MLP widths of the up-sampling levels, coarsest first, one per
            set-abstraction level; only :class:`PointNet2PerPoint` uses them.
    """

    set_abstractions: tuple[SetAbstractionSpec, ...]
    feature_propagations: tuple[tuple[int, ...], ...] = ()

    def __post_init__(self) -> None:
        if not self.set_abstractions:
            raise ValueError("a PointNet++ needs at least one set-abstraction level")
        if any(spec.group_all for spec in self.set_abstractions[:-1]):
            raise ValueError("only the last set-abstraction level may group all points")
        levels = len(self.set_abstractions)
        if self.feature_propagations and len(self.feature_propagations) != levels:
            raise ValueError("give one feature-propagation MLP per set-abstraction level")

    @classmethod
    def cpu(cls) -> PointNet2Config:
        """Small network (widths <= 128) that trains on two CPU cores with 1024-point clouds."""
        return cls(
            set_abstractions=(
                SetAbstractionSpec(256, 0.2, 32, (32, 32, 64)),
                SetAbstractionSpec(64, 0.4, 32, (64, 64, 128)),
                SetAbstractionSpec(None, None, None, (128, 128, 128)),
            ),
            feature_propagations=((128, 128), (128, 64), (64, 64)),
        )

    @classmethod
    def paper(cls) -> PointNet2Config:
        """The original single-scale-grouping sizes (classification SA, part-segmentation FP)."""
        return cls(
            set_abstractions=(
                SetAbstractionSpec(512, 0.2, 32, (64, 64, 128)),
                SetAbstractionSpec(128, 0.4, 64, (128, 128, 256)),
                SetAbstractionSpec(None, None, None, (256, 512, 1024)),
            ),
            feature_propagations=((256, 256), (256, 128), (128, 128, 128)),
        )


def _set_abstractions(in_channels: int, config: PointNet2Config) -> nn.ModuleList:
    levels = nn.ModuleList()
    for spec in config.set_abstractions:
        levels.append(SetAbstraction(
            spec.npoint, spec.radius, spec.nsample, in_channels, spec.mlp, spec.group_all
        ))
        in_channels = spec.mlp[-1]
    return levels


class PointNet2Encoder(nn.Module):
    """Cloud -> global feature vector: set-abstraction levels ending with a group-all level.

    Args:
        in_channels: per-point feature channels besides xyz (e.g. 3 for normals), 0 for none.
        config: sizes; the last level must group all points. Default :meth:`PointNet2Config.cpu`.
    """

    def __init__(self, in_channels: int = 0, config: PointNet2Config | None = None) -> None:
        super().__init__()
        config = PointNet2Config.cpu() if config is None else config
        if not config.set_abstractions[-1].group_all:
            raise ValueError("the encoder's last set-abstraction level must group all points")
        self.in_channels = in_channels
        self.levels = _set_abstractions(in_channels, config)
        self.out_channels = config.set_abstractions[-1].mlp[-1]

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """(B, N, 3) points and (B, N, C) features or None -> (B, F) global features.

        ``generator`` seeds random FPS starts at every level; default deterministic.
        """
        for level in self.levels:
            xyz, features = level(xyz, features, generator)
        return features[:, 0]


class PointNet2PerPoint(nn.Module):
    """Cloud -> one feature vector per input point, in input order (SA down, FP up).

    The finest up-sampling level joins the input xyz and features as skip features, as the
    original part-segmentation network does, so points between centroids are told apart
    even without input features.

    Args:
        in_channels: per-point feature channels besides xyz, 0 for none.
        config: sizes, with one feature-propagation MLP per level. Default
            :meth:`PointNet2Config.cpu`.
    """

    def __init__(self, in_channels: int = 0, config: PointNet2Config | None = None) -> None:
        super().__init__()
        config = PointNet2Config.cpu() if config is None else config
        if not config.feature_propagations:
            raise ValueError("the per-point network needs feature_propagations in its config")
        self.in_channels = in_channels
        self.down = _set_abstractions(in_channels, config)
        # Skip channels of each level's fine side, finest first: xyz + input, then SA outputs.
        skips = [3 + in_channels] + [spec.mlp[-1] for spec in config.set_abstractions[:-1]]
        coarse = config.set_abstractions[-1].mlp[-1]
        self.up = nn.ModuleList()
        for widths, skip in zip(config.feature_propagations, reversed(skips)):
            self.up.append(FeaturePropagation(coarse + skip, widths))
            coarse = widths[-1]
        self.out_channels = coarse

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        rigid: bool = False,
    ) -> torch.Tensor:
        """(B, N, 3) points and (B, N, C) features or None -> (B, N, F) per-point features.

        ``rigid``: the batch items are rigid motions of one cloud (point i of every item is
        the same point moved). Farthest point sampling, ball queries and the interpolation's
        neighbours depend only on distances between points, so they are computed once, on
        item 0, and used for every item: the same function, up to the float rounding of
        distances that ties or radius borders can turn (checked on a real cloud in
        tests/test_predict_batched.py), at a fraction of the cost.
        """
        _check_features(features, xyz, self.in_channels, "features")
        finest_skip = xyz if features is None else torch.cat([xyz, features], dim=-1)
        level_xyz, level_features = [xyz], [finest_skip]
        current = features
        for level in self.down:
            new_xyz, current = level(level_xyz[-1], current, generator, rigid)
            level_xyz.append(new_xyz)
            level_features.append(current)
        for step, level in enumerate(self.up):
            fine = len(self.down) - 1 - step
            current = level(level_xyz[fine], level_xyz[fine + 1], level_features[fine], current,
                            rigid)
        return current

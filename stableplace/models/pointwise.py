"""A shared MLP of 1×1 convolutions as matrix products on channel-last memory.

:func:`stableplace.models.inference.for_inference` puts one in place of each PointNet++
shared MLP (and head) of a prediction copy, batch norms folded in; the set abstraction
then calls :meth:`PointwiseMLP.max_over`.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

#: The batch norms a pointwise MLP folds into the convolution before each.
NORMS = (nn.BatchNorm1d, nn.BatchNorm2d)


def is_pointwise(sequential: nn.Sequential) -> bool:
    """True for a sequence of stride-1, unpadded 1×1 convolutions, batch norms and ReLUs
    (what :func:`stableplace.models.pointnet2.shared_mlp_2d` and ``shared_mlp_1d`` build),
    starting with a convolution and with each norm right after a convolution."""
    modules = flatten(sequential)
    if not modules or not isinstance(modules[0], (nn.Conv1d, nn.Conv2d)):
        return False
    for before, module in zip([None] + modules, modules):
        if isinstance(module, (nn.Conv1d, nn.Conv2d)):
            if (any(k != 1 for k in module.kernel_size) or any(s != 1 for s in module.stride)
                    or any(p != 0 for p in module.padding) or module.groups != 1):
                return False
        elif isinstance(module, NORMS):
            if not isinstance(before, (nn.Conv1d, nn.Conv2d)):
                return False
        elif not isinstance(module, nn.ReLU):
            return False
    return True


class PointwiseMLP(nn.Module):
    """A shared MLP of 1×1 convolutions (batch norms folded in) as matrix products.

    Takes and returns channel-first tensors ``(B, C, *spatial)`` like the convolutions it
    replaces; it works on the channel-last memory behind them (no copy when the input is
    a permuted view of channel-last memory, as in PointNet++), and its output is a
    channel-first view of channel-last memory.
    """

    def __init__(self, layers: list[tuple[torch.Tensor, torch.Tensor, bool]]):
        super().__init__()
        self.relus = [relu for _, _, relu in layers]
        # (in, out) weights so that rows @ weight needs no transpose at call time.
        self.weights = nn.ParameterList(nn.Parameter(w.t().contiguous(), requires_grad=False)
                                        for w, _, _ in layers)
        self.biases = nn.ParameterList(nn.Parameter(b.clone(), requires_grad=False)
                                       for _, b, _ in layers)

    @classmethod
    def from_sequential(cls, sequential: nn.Sequential) -> PointwiseMLP:
        """The MLP of an eval-mode sequence of 1×1 convolutions, batch norms and ReLUs
        (nested sequences allowed; see :func:`is_pointwise`)."""
        layers: list[tuple[torch.Tensor, torch.Tensor, bool]] = []
        pending: nn.Module | None = None
        for module in flatten(sequential):
            if isinstance(module, (nn.Conv1d, nn.Conv2d)):
                if pending is not None:
                    layers.append((*_weight_and_bias(pending), False))
                pending = module
            elif isinstance(module, NORMS):
                pending = fuse_conv_bn_eval(pending, module)
            elif isinstance(module, nn.ReLU):
                layers.append((*_weight_and_bias(pending), True))
                pending = None
        if pending is not None:
            layers.append((*_weight_and_bias(pending), False))
        return cls(layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, *spatial) → (B, C', *spatial)."""
        channels_last = x.movedim(1, -1)
        return self._rows(channels_last, len(self.weights)).reshape(
            *channels_last.shape[:-1], -1).movedim(-1, 1)

    def max_over(self, x: torch.Tensor, dim: int) -> torch.Tensor:
        """The MLP on channel-last ``x`` (…, C), then the maximum over ``dim``: what
        PointNet++'s set abstraction does with a group's neighbours, (B, S, K, C) →
        (B, S, C') for ``dim`` = 2.

        The last layer's bias and ReLU are added after the maximum: both are the same for
        every neighbour and monotonic, so the result is the same, one full pass cheaper.
        """
        hidden = self._rows(x, len(self.weights) - 1).reshape(*x.shape[:-1], -1)
        pooled = (hidden @ self.weights[-1]).amax(dim=dim) + self.biases[-1]
        return pooled.relu_() if self.relus[-1] else pooled

    def _rows(self, x: torch.Tensor, layers: int) -> torch.Tensor:
        """The first ``layers`` layers on channel-last ``x``, as (rows, channels)."""
        rows = x.reshape(-1, x.shape[-1])
        for weight, bias, relu in zip(self.weights[:layers], self.biases[:layers],
                                      self.relus[:layers]):
            rows = torch.addmm(bias, rows, weight)
            if relu:
                rows.relu_()
        return rows


def _weight_and_bias(conv: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """(out, in) weight and (out,) bias of a 1×1 convolution (zero bias when it has none)."""
    weight = conv.weight.detach().reshape(conv.weight.shape[0], -1)
    bias = conv.bias.detach() if conv.bias is not None else weight.new_zeros(weight.shape[0])
    return weight, bias


def flatten(sequential: nn.Sequential) -> list[nn.Module]:
    """The layers of a sequence, nested sequences opened."""
    out: list[nn.Module] = []
    for module in sequential.children():
        out += flatten(module) if isinstance(module, nn.Sequential) else [module]
    return out

"""Prediction-only copies of the trained networks: batch norm folded into the layer before it.

In eval mode a batch norm is an affine map per channel, ``y = (x − μ) γ / √(σ² + ε) + β``,
so it can be merged into the weights and bias of the convolution or linear layer it
follows; :func:`for_inference` returns such a copy, which computes the same function up
to float rounding (about 1e-6 relative) with one pass over each activation instead of
three (convolution, normalisation, activation). Shared MLPs made of 1×1 convolutions
(PointNet++'s, the heads') become :class:`PointwiseMLP`: matrix products on channel-last
memory, which is how their inputs are laid out already, instead of convolutions. Set
abstractions group and encode :data:`GROUP_CHUNK` batch items at a time.

The copy is for inference only: it has no batch norms left to train, and the original
network (whose state dict the weights files hold) is not changed.

:func:`map_batches` runs such a copy over a batch in passes, on as many cores as torch
may use.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval, fuse_linear_bn_eval

from stableplace.models.pointnet2 import SetAbstraction
from stableplace.models.pointwise import NORMS, PointwiseMLP, is_pointwise
from stableplace.models.resnet import BasicBlock

#: Batch items a prediction copy's set abstractions group and encode at a time
#: (:attr:`stableplace.models.pointnet2.SetAbstraction.group_chunk`); measured in
#: docs/experiments/2026-12-25-prediction-speed.md.
GROUP_CHUNK = 8


def for_inference(network: nn.Module) -> nn.Module:
    """An eval-mode copy of ``network`` with every batch norm folded into the convolution
    or linear layer before it and 1×1-convolution MLPs as :class:`PointwiseMLP`; no
    gradients. The same outputs as ``network.eval()`` up to float rounding."""
    folded = copy.deepcopy(network).eval()
    _fold(folded)
    for module in folded.modules():
        if isinstance(module, SetAbstraction):
            module.group_chunk = GROUP_CHUNK
    for parameter in folded.parameters():
        parameter.requires_grad_(False)
    return folded


def _fold(module: nn.Module) -> None:
    for name, child in module.named_children():
        if isinstance(child, nn.Sequential) and is_pointwise(child):
            setattr(module, name, PointwiseMLP.from_sequential(child))
        else:
            _fold(child)
    if isinstance(module, nn.Sequential):
        children = list(module.children())
        for index, (layer, norm) in enumerate(zip(children, children[1:])):
            if isinstance(norm, NORMS):
                module[index] = _fused(layer, norm)
                module[index + 1] = nn.Identity()
    elif isinstance(module, BasicBlock):
        module.conv1, module.bn1 = fuse_conv_bn_eval(module.conv1, module.bn1), nn.Identity()
        module.conv2, module.bn2 = fuse_conv_bn_eval(module.conv2, module.bn2), nn.Identity()


def _fused(layer: nn.Module, norm: nn.Module) -> nn.Module:
    if isinstance(layer, nn.Linear):
        return fuse_linear_bn_eval(layer, norm)
    if isinstance(layer, (nn.Conv1d, nn.Conv2d)) and not isinstance(layer, nn.ConvTranspose2d):
        return fuse_conv_bn_eval(layer, norm)
    raise ValueError(f"cannot fold a batch norm into {type(layer).__name__}")


def map_batches(function: Callable[[torch.Tensor], torch.Tensor], items: torch.Tensor,
                batch: int) -> torch.Tensor:
    """``torch.cat([function(part) for part in items.split(batch)])``, without gradients,
    on torch's current thread count T (``torch.get_num_threads()``).

    With T > 1 the passes go to T Python threads, each running its passes with torch on
    one thread (:func:`one_torch_thread`; torch releases the interpreter in its kernels,
    so the threads run at once). A prediction pass is thousands of small operations
    (farthest point sampling alone is a loop of 256 steps), which torch's own threads
    split with a synchronisation each; whole passes on separate cores do not wait for each
    other (measured in docs/experiments/2026-12-25-prediction-speed.md). The passes are
    the same whatever T, so the result is too, bit for bit: a network's rounding depends
    on the size of its pass. Not for use from several threads at once: the thread count is
    process-wide.
    """
    passes = items.split(batch)
    workers = min(torch.get_num_threads(), len(passes))
    if workers <= 1:
        with torch.no_grad():
            return torch.cat([function(part) for part in passes])

    def run(part: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():                # grad mode is per thread
            return function(part)
    with one_torch_thread(), ThreadPoolExecutor(workers) as pool:
        return torch.cat(list(pool.map(run, passes)))


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """torch on one thread inside the block, its thread count restored after.

    Also what keeps a prediction the same whatever the thread count: torch's threads split
    a reduction differently by their number, and D's discrete steps (farthest point
    sampling, ball and cell boundaries) turn a difference of 1e-5 in G's rotations into
    one of 0.1 in a score."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)

"""Seconds per batch of the two placement discriminators on CPU (two threads).

    .venv/bin/python benchmarks/bench_discriminator.py [--threads 2] [--repeats 5] [--preset cpu]

Prints the train-mode forward and forward+backward time of "ours" (set abstraction ->
feature planes -> U-Nets -> ResNet-18) and "pn2" (PointNet++ baseline) at B=16 and
N = 1024 object + 256 table points, plus the eval-mode no-grad forward used for scoring, and
for "ours" the share of each stage. Timings are medians of ``--repeats`` runs after one
warm-up run (the first call pays for allocation and kernel selection); the CPU time next to
each is the process's. On a machine shared with other jobs the wall times of two threads can
exceed those of one (each thread waits for the other at every barrier while it is
descheduled); compare with ``--threads 1`` there.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import torch

from stableplace.models.discriminator import (
    DiscriminatorConfig,
    PlacementDiscriminator,
    build_discriminator,
)

BATCH, OBJECT_POINTS, TABLE_POINTS = 16, 1024, 256


def median_seconds(run: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and process-CPU seconds of ``run`` over ``repeats`` calls after a warm-up."""
    run()
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        run()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls), statistics.median(cpus)


def placed_batch(generator: torch.Generator) -> torch.Tensor:
    """(B, N, 4) stand-in for ``placed_input``: object points in [-1, 1]² × [0, 2], table grid."""
    objects = torch.rand(BATCH, OBJECT_POINTS, 3, generator=generator) * 2
    objects = objects - torch.tensor([1.0, 1.0, 0.0])
    side = int(TABLE_POINTS**0.5)
    axis = torch.linspace(-1.4, 1.4, side)
    grid = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), dim=-1).reshape(-1, 2)
    table = torch.cat([grid, torch.zeros(len(grid), 1)], dim=-1).expand(BATCH, -1, -1)
    xyz = torch.cat([objects, table], dim=1)
    indicator = torch.cat(
        [torch.ones(BATCH, OBJECT_POINTS, 1), torch.zeros(BATCH, len(grid), 1)], dim=1
    )
    return torch.cat([xyz, indicator], dim=-1)


def forward_backward(network: torch.nn.Module, points: torch.Tensor) -> None:
    network.zero_grad(set_to_none=True)
    network(points).sum().backward()


def milliseconds(pair: tuple[float, float]) -> str:
    return f"{1000 * pair[0]:.0f} ms (cpu {1000 * pair[1]:.0f})"


def bench_variant(
    variant: str, config: DiscriminatorConfig, points: torch.Tensor, repeats: int
) -> None:
    network = build_discriminator(variant, config).train()
    forward = median_seconds(lambda: network(points), repeats)
    both = median_seconds(lambda: forward_backward(network, points), repeats)
    network.eval()
    with torch.no_grad():
        inference = median_seconds(lambda: network(points), repeats)
    parameters = sum(p.numel() for p in network.parameters())
    print(f"{variant:4s} B={BATCH} N={points.shape[1]}, {parameters / 1e3:.0f}k params: "
          f"forward {milliseconds(forward)}, forward+backward {milliseconds(both)}, "
          f"eval no-grad forward {milliseconds(inference)} per batch")


def bench_stages(config: DiscriminatorConfig, points: torch.Tensor, repeats: int) -> None:
    """Forward+backward time of each stage of "ours", each fed detached inputs."""
    network = PlacementDiscriminator(config).train()
    planes = [plane.detach() for plane in network.feature_planes(points)]
    stacked = torch.cat(planes, dim=1)
    stages = {
        "set abstraction + projection": lambda: sum(
            p.sum() for p in network.feature_planes(points)
        ).backward(),
        "three U-Nets": lambda: sum(network.unets[name](plane).sum()
                                    for name, plane in zip(network.unets, planes)).backward(),
        "ResNet-18": lambda: network.classifier(stacked).sum().backward(),
    }
    parts = ", ".join(
        f"{name} {milliseconds(median_seconds(run, repeats))}" for name, run in stages.items()
    )
    print(f"ours forward+backward by stage: {parts}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--preset", choices=("cpu", "paper"), default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)  # module initialisation draws from the global generator
    config = DiscriminatorConfig.cpu() if args.preset == "cpu" else DiscriminatorConfig.paper()
    points = placed_batch(torch.Generator().manual_seed(0))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.preset} preset")
    for variant in ("ours", "pn2"):
        bench_variant(variant, config, points, args.repeats)
    bench_stages(config, points, args.repeats)


if __name__ == "__main__":
    main()

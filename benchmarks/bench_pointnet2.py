"""Seconds per batch of the PointNet++ networks and ops on CPU (two threads).

    .venv/bin/python benchmarks/bench_pointnet2.py [--threads 2] [--repeats 5]

Prints the forward and forward+backward time of the ``cpu`` preset encoder and per-point
network at B=16, N=1024, then farthest point sampling and ball query against their naive
twins on a small cloud. Timings are medians of ``--repeats`` runs after one warm-up run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import torch

from stableplace.models.ops import (
    ball_query,
    ball_query_naive,
    farthest_point_sample,
    farthest_point_sample_naive,
    gather_points,
)
from stableplace.models.pointnet2 import PointNet2Config, PointNet2Encoder, PointNet2PerPoint


def median_seconds(run: Callable[[], object], repeats: int) -> float:
    run()  # warm-up: first calls pay for allocation and kernel selection
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def forward_backward(network: torch.nn.Module, xyz: torch.Tensor) -> None:
    network.zero_grad(set_to_none=True)
    network(xyz).sum().backward()


def bench_networks(repeats: int, generator: torch.Generator) -> None:
    xyz = torch.rand(16, 1024, 3, generator=generator) * 2 - 1
    for network in (PointNet2Encoder(0, PointNet2Config.cpu()),
                    PointNet2PerPoint(0, PointNet2Config.cpu())):
        network.train()
        forward = median_seconds(lambda: network(xyz), repeats)
        both = median_seconds(lambda: forward_backward(network, xyz), repeats)
        with torch.no_grad():
            inference = median_seconds(lambda: network.eval()(xyz), repeats)
        parameters = sum(p.numel() for p in network.parameters())
        print(f"{type(network).__name__:18s} cpu preset, B=16 N=1024, "
              f"{parameters / 1e3:.0f}k params: "
              f"forward {1000 * forward:.0f} ms, forward+backward {1000 * both:.0f} ms, "
              f"eval no-grad forward {1000 * inference:.0f} ms per batch")


def bench_ops(repeats: int, generator: torch.Generator) -> None:
    batch, points, npoint, radius, nsample = 2, 256, 64, 0.4, 16
    xyz = torch.rand(batch, points, 3, generator=generator) * 2 - 1
    centres = gather_points(xyz, farthest_point_sample(xyz, npoint))
    cases = {
        "farthest_point_sample": (lambda: farthest_point_sample(xyz, npoint),
                                  lambda: farthest_point_sample_naive(xyz, npoint)),
        "ball_query": (lambda: ball_query(radius, nsample, xyz, centres),
                       lambda: ball_query_naive(radius, nsample, xyz, centres)),
    }
    for name, (fast, naive) in cases.items():
        fast_s, naive_s = median_seconds(fast, repeats), median_seconds(naive, 1)
        print(f"{name:22s} B={batch} N={points} S={npoint}: {1000 * fast_s:.2f} ms, "
              f"naive {1000 * naive_s:.0f} ms ({naive_s / fast_s:.0f}x)")
    large = torch.rand(16, 1024, 3, generator=generator) * 2 - 1
    large_centres = gather_points(large, farthest_point_sample(large, 256))
    fps_s = median_seconds(lambda: farthest_point_sample(large, 256), repeats)
    ball_s = median_seconds(lambda: ball_query(0.2, 32, large, large_centres), repeats)
    print(f"at the first SA level (B=16 N=1024 S=256 K=32): "
          f"farthest_point_sample {1000 * fps_s:.1f} ms, "
          f"ball_query {1000 * ball_s:.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)  # module initialisation draws from the global generator
    generator = torch.Generator().manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    bench_networks(args.repeats, generator)
    bench_ops(args.repeats, generator)


if __name__ == "__main__":
    main()

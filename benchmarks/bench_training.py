"""Training steps per second and inference time per object, for each stage (cpu preset).

    .venv/bin/python benchmarks/bench_training.py [--threads 2] [--batch 16] [--points 1024]

Uses random clouds of the right shapes, so it needs no dataset.
"""

from __future__ import annotations

import argparse
import time

import torch

from stableplace.training.stages import SampleSizes, make_stage


def fake_batch(stage_name: str, batch: int, sizes: SampleSizes) -> dict:
    generator = torch.Generator().manual_seed(0)
    points = torch.randn(batch, sizes.points, 3, generator=generator)
    points /= points.norm(dim=-1).max(dim=1).values[:, None, None]
    if stage_name == "generator":
        rotations = torch.linalg.qr(torch.randn(batch, sizes.targets, 3, 3,
                                                generator=generator))[0]
        return {"points": points, "rotations": rotations * torch.det(rotations)[..., None, None]}
    if stage_name == "refiner":
        return {"points": points, "plane": torch.tensor([[0.0, 0.0, -0.6]]).repeat(batch, 1)}
    with_plane = sizes.points + sizes.plane_side ** 2
    cloud = torch.cat([torch.rand(batch, with_plane, 3, generator=generator),
                       torch.ones(batch, with_plane, 1)], -1)
    return {"points": cloud, "label": torch.randint(0, 2, (batch,), generator=generator)}


def time_it(function, repeats: int) -> float:
    function()
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--noises", type=int, default=1024, help="G outputs at inference")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    sizes = SampleSizes(points=args.points)
    for name, variant in (("generator", "ours"), ("refiner", "ours"),
                          ("discriminator", "ours"), ("discriminator", "pn2")):
        stage = make_stage(name, variant, sizes)
        model = stage.build_model("cpu")
        optimiser = torch.optim.Adam(model.parameters())
        batch = fake_batch(name, args.batch, sizes)

        def train_step():
            loss, _ = stage.loss(model, batch, None)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()

        step = time_it(train_step, args.repeats)
        model.eval()
        with torch.no_grad():
            if name == "generator":
                single = batch["points"][:1]
                noise = model.sample_noise(1, args.noises)
                infer = time_it(lambda: model(single, noise), args.repeats)
                what = f"1 cloud × {args.noises} noises"
            else:
                # After G, R and D each see one cloud per kept orientation.
                many = batch["points"][:1].repeat(64, 1, 1)
                infer = time_it(lambda: model(many), args.repeats)
                what = "64 orientations of 1 cloud"
        print(f"{name}/{variant}: {1 / step:.2f} training steps/s (batch {args.batch}, "
              f"{args.points} points), inference {1000 * infer:.0f} ms for {what}")


if __name__ == "__main__":
    main()

"""Data-parallel training: two gloo processes on CPU under torchrun follow one process."""

import csv
import subprocess
import sys

import pytest


def _train(data, out, distributed: bool):
    args = ["train", "refiner", "--data", str(data), "-o", str(out), "--epochs", "1",
            "--steps-per-epoch", "4", "--batch-size", "4", "--points", "256",
            "--checkpoint-every", "1", "--threads", "1", "--quiet"]
    if distributed:
        command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                   "--nproc-per-node", "2", "-m", "stableplace", *args, "--distributed"]
    else:
        command = [sys.executable, "-m", "stableplace", *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    with open(out / "log.csv") as f:
        return [(int(r["step"]), r["split"], float(r["loss"])) for r in csv.DictReader(f)]


def test_two_process_run_keeps_replicas_equal_and_follows_one_process(tiny_dataset, tmp_path):
    # checkpoint-every 1: after every step the ranks compare their weights and the run
    # stops with an error if they differ.
    ddp = _train(tiny_dataset, tmp_path / "ddp", distributed=True)
    single = _train(tiny_dataset, tmp_path / "single", distributed=False)
    assert [(s, split) for s, split, _ in ddp] == [(s, split) for s, split, _ in single]
    assert [s for s, split, _ in ddp if split == "train"] == [1, 2, 3, 4]   # rank 0 alone logs
    for (_, _, a), (_, _, b) in zip(ddp, single):
        # The same samples per step; only batch-norm statistics are per process.
        assert a == pytest.approx(b, rel=0.15)


def test_distributed_outside_torchrun_is_a_clear_error(tiny_dataset, tmp_path):
    result = subprocess.run([sys.executable, "-m", "stableplace", "train", "refiner", "--data",
                             str(tiny_dataset), "-o", str(tmp_path / "x"), "--distributed"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "runs under torchrun" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1

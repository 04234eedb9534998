"""Executors: one process, a process pool and a local Ray instance give the same files."""

import json
import os
import subprocess
import sys

import pytest

from kill_resume import kill_midway_and_rerun

from stableplace.dataset.build import Recipe, build_dataset, object_specs
from stableplace.dataset.storage import object_files
from stableplace.errors import StableplaceError
from stableplace.objects.meshio import load_objects
from stableplace.parallel import Executor, run_tasks

ray = pytest.importorskip("ray")
CLI = [sys.executable, "-m", "stableplace"]


@pytest.fixture
def local_ray():
    """A local Ray instance with two CPUs, started by the test as the issue asks."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    # Tasks defined in this test module must travel by value: Ray's workers cannot
    # import a file of the tests folder.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


# The count lives in the environment: functions sent by value carry copies of their
# module's globals, the process environment is the worker's own.
_INIT_COUNT = "STABLEPLACE_TEST_INITIALISED"


def _count_init():
    os.environ[_INIT_COUNT] = str(int(os.environ.get(_INIT_COUNT, "0")) + 1)


def _square_with_init_count(x):
    return x * x, int(os.environ.get(_INIT_COUNT, "0"))


def _fail_on_three(x):
    if x == 3:
        raise StableplaceError("object 3 is broken")
    return x


def test_process_pool_and_local_ray_write_identical_dataset_files(mesh_folder, tmp_path,
                                                                 local_ray):
    specs = object_specs(load_objects([mesh_folder]))
    recipe = Recipe(drops=60, placements=8, observations=1, seed=5)
    build_dataset(tmp_path / "pool", specs, recipe, Executor("process", 2),
                  show_progress=False)
    build_dataset(tmp_path / "ray", specs, recipe, Executor("ray", 2), show_progress=False)
    assert ray.is_initialized(), "a Ray instance the caller started must be left running"
    pool_files, ray_files = object_files(tmp_path / "pool"), object_files(tmp_path / "ray")
    assert [f.name for f in pool_files] == [f.name for f in ray_files]
    assert len(ray_files) == 4
    for a, b in zip(pool_files, ray_files):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert ((tmp_path / "pool" / "manifest.json").read_text()
            == (tmp_path / "ray" / "manifest.json").read_text())


def test_run_tasks_initialises_each_ray_worker_once_and_raises_the_task_error(local_ray):
    results = list(run_tasks(_square_with_init_count, [(i,) for i in range(12)],
                             Executor("ray", 2), initializer=_count_init))
    assert sorted(r[0] for r in results) == [i * i for i in range(12)]
    assert {r[1] for r in results} == {1}      # every task saw exactly one initialisation
    with pytest.raises(StableplaceError, match="object 3 is broken"):
        list(run_tasks(_fail_on_three, [(i,) for i in range(6)], Executor("ray", 2)))


def test_process_pool_streams_results_and_raises_the_task_error():
    executor = Executor("process", 2)
    got = list(run_tasks(abs, ((-i,) for i in range(20)), executor))
    assert sorted(got) == list(range(20))
    with pytest.raises(StableplaceError, match="object 3 is broken"):
        list(run_tasks(_fail_on_three, [(i,) for i in range(6)], executor))


def test_executor_errors_are_one_line(monkeypatch, mesh_folder, tmp_path):
    with pytest.raises(StableplaceError, match="unknown executor"):
        Executor("dask")
    with pytest.raises(StableplaceError, match="--address is for --executor ray"):
        Executor("process", address="auto")
    monkeypatch.setitem(sys.modules, "ray", None)     # as if Ray were not installed
    with pytest.raises(StableplaceError, match=r"pip install 'stableplace\[ray\]'"):
        Executor("ray")
    result = subprocess.run([*CLI, "dataset", "build", "--meshes", str(mesh_folder), "--drops",
                             "10", "--executor", "spark", "-o", str(tmp_path / "x")],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "error: Invalid value for '--executor': 'spark' is not one of 'process', 'ray'. "
        "(see --help)"]
    assert not (tmp_path / "x").exists()


def test_killed_ray_build_loses_no_finished_object(mesh_folder, tmp_path):
    out = tmp_path / "ds"
    args = [*CLI, "dataset", "build", "--meshes", str(mesh_folder), "--drops", "300",
            "--touching", "10", "--observations", "1", "-o", str(out), "--quiet",
            "--executor", "ray", "--workers", "2"]
    # The whole process group: the driver and the Ray processes it started, as a Ctrl-C
    # or a job scheduler would.
    kill_midway_and_rerun(args, out, objects=4, timeout=180, kill_group=True)


def test_evaluate_on_ray_gives_the_results_of_one_process(tiny_dataset, weights_folder,
                                                          tmp_path):
    def evaluate(out, *executor):
        command = [*CLI, "evaluate", "--objects", str(tiny_dataset), "-o", str(out),
                   "--weights", str(weights_folder), "--noises", "16", "--methods",
                   "ours,hull_cloud", "--select", "3", "--quiet", "--json", *executor]
        result = subprocess.run(command, capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
        return {p.name: json.loads(p.read_text())
                for p in sorted((out / "objects").glob("*.json"))}

    alone = evaluate(tmp_path / "one")
    on_ray = evaluate(tmp_path / "ray", "--executor", "ray", "--workers", "2")
    assert alone.keys() == on_ray.keys() and len(alone) == 2
    for name in alone:
        assert alone[name]["methods"] == on_ray[name]["methods"], name
        assert alone[name]["d_to"] == on_ray[name]["d_to"], name


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.add(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_sigterm_stops_the_workers_of_a_pooled_job(mesh_folder, tmp_path):
    import signal
    import time
    # Each object takes many seconds to drop, so workers that outlived the job would
    # still be at their first task when the check runs.
    process = subprocess.Popen([sys.executable, "-m", "stableplace", "dataset", "build",
                                "--meshes", str(mesh_folder), "--drops", "20000",
                                "--workers", "2", "-o", str(tmp_path / "ds"), "--quiet"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    workers: set[int] = set()
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.2)
        # The pool's workers, not its resource tracker: they import stableplace.
        workers = {pid for pid in _children(process.pid)
                   if "spawn_main" in open(f"/proc/{pid}/cmdline").read()}
    assert len(workers) >= 2
    time.sleep(2.0)      # the workers are busy with their first objects
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 130 and "finished work is kept" in stderr
    deadline = time.time() + 5
    while time.time() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers)

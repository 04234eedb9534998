"""The package's one atomic writer and its folder lock (stableplace.io)."""

import json
import os
import stat

import pytest

from stableplace.errors import StableplaceError
from stableplace.io import (check_output_file, check_output_folder, folder_lock,
                            write_atomic, write_json_atomic)


@pytest.fixture
def umask():
    """Set a umask for the test; the old one comes back afterwards."""
    saved = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(saved)


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_umask_mode(tmp_path, umask, mask, mode):
    umask(mask)
    path = tmp_path / "a.json"
    write_json_atomic(path, {"x": 1})
    assert stat.S_IMODE(path.stat().st_mode) == mode
    assert json.loads(path.read_text()) == {"x": 1}


def test_torch_and_hdf5_writers_keep_the_umask_mode(tmp_path, umask):
    """Writers that open the temporary file by name (torch.save, h5py) truncate it and so
    keep the mode it was made with."""
    import torch

    from stableplace.training.checkpoints import save_atomic
    umask(0o022)
    save_atomic({"w": torch.ones(2)}, tmp_path / "model.pt")
    assert stat.S_IMODE((tmp_path / "model.pt").stat().st_mode) == 0o644


@pytest.mark.parametrize("failure", [KeyboardInterrupt, OSError, ValueError])
def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, failure):
    path = tmp_path / "plan.json"
    path.write_text("old\n")

    def write(stream):
        stream.write(b"half a fi")
        raise failure("stop")

    with pytest.raises(failure):
        write_atomic(path, write)
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


def test_output_checks_make_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    for check, path, message in [
            (check_output_file, tmp_path, "is a folder"),
            (check_output_file, tmp_path / "file" / "x.json", "is a file, not a folder"),
            (check_output_folder, tmp_path / "file", "is a file, not a folder"),
            (check_output_folder, "/proc/nowhere/ds", "cannot write")]:
        with pytest.raises(StableplaceError, match=message):
            check(path)
    check_output_file(tmp_path / "new" / "deeper" / "x.json")
    check_output_folder(tmp_path / "new" / "ds")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_the_lock_is_exclusive_and_released(tmp_path):
    with folder_lock(tmp_path, "built"):
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())
        # flock is per open file: a second open in the same process conflicts too.
        with pytest.raises(StableplaceError, match=rf"being built by another process "
                                                   rf"\(pid {os.getpid()}\)"):
            with folder_lock(tmp_path, "built"):
                pass
    with folder_lock(tmp_path):
        pass

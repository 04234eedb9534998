"""Writing files: the package's one atomic writer, output-path checks and folder locks.

Every file stableplace writes goes through :func:`atomic_path` (or the helpers built on it):
the content is written to a temporary file in the target's folder, flushed to disk and
renamed over the target, so a reader never sees half a file and a killed job leaves either
the old file or the new one. The file gets the permissions of a plain ``open()``
(``0o666`` less the umask), not :mod:`tempfile`'s ``0o600``.

Temporary files are named ``.<target name>.<pid>.<random>.tmp``; :func:`atomic_path`
removes its own on any failure, ``KeyboardInterrupt`` included.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from stableplace.errors import StableplaceError

#: Suffix of every temporary file :func:`atomic_path` makes (for clean-up of killed jobs).
TEMPORARY_SUFFIX = ".tmp"


def temporary_name(path: Path) -> Path:
    """A fresh temporary name beside ``path`` (hidden, unique to this process and call)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}"
                          f"{TEMPORARY_SUFFIX}")


@contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``, else it is removed.

    The temporary file already exists (empty, mode ``0o666`` less the umask) so that writers
    which truncate it (``open(…, "wb")``, ``torch.save``, ``h5py.File(…, "w")``) keep that
    mode. Parent folders are created. After the block the file is fsynced and renamed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_name(path)
    os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield temporary
        _fsync(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _fsync(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def write_atomic(path, write: Callable[[BinaryIO], None]) -> None:
    """Write ``path`` atomically by calling ``write(stream)`` on a binary stream."""
    with atomic_path(path) as temporary, open(temporary, "wb") as stream:
        write(stream)


def write_bytes_atomic(path, data: bytes) -> None:
    write_atomic(path, lambda stream: stream.write(data))


def write_text_atomic(path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path, data) -> None:
    """Write ``data`` as indented JSON (one space, as every JSON file of the package)."""
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")


def remove_temporaries(folder: Path) -> None:
    """Delete the temporary files killed jobs left in ``folder``.

    Only safe while the caller holds the folder's :func:`folder_lock`: another job's
    temporary file may be mid-write otherwise.
    """
    for stale in Path(folder).glob(f".*{TEMPORARY_SUFFIX}"):
        stale.unlink(missing_ok=True)


# -- output paths ---------------------------------------------------------------------------
def check_output_file(path, option: str = "-o") -> Path:
    """Check, before any long work, that a file can be written at ``path``; nothing is made.

    Raises:
        StableplaceError: ``path`` is a folder, lies under a file, or its folder (the
            nearest one that exists) cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise StableplaceError(f"{option} {path}: is a folder; give a file name")
    _check_writable_ancestor(path.parent, path, option)
    return path


def check_output_folder(path, option: str = "-o") -> Path:
    """Check, before any long work, that ``path`` is or can be made a writable folder.

    Raises:
        StableplaceError: ``path`` is a file, lies under a file, or cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise StableplaceError(f"{option} {path}: is a file, not a folder")
    _check_writable_ancestor(path, path, option)
    return path


def _check_writable_ancestor(folder: Path, target: Path, option: str) -> None:
    """The nearest existing folder at or above ``folder`` must accept a new file.

    Probed by creating (and removing) a temporary file, which also catches what
    ``os.access`` misses for root: read-only mounts and pseudo-filesystems like /proc.
    """
    existing = folder.absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise StableplaceError(f"{option} {target}: {existing} is a file, not a folder")
    probe = temporary_name(existing / "write-check")
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError as exc:
        raise StableplaceError(f"{option} {target}: cannot write in {existing} "
                               f"({exc.strerror or type(exc).__name__})") from None
    probe.unlink(missing_ok=True)


# -- locks ----------------------------------------------------------------------------------
LOCK_NAME = ".lock"


@contextmanager
def folder_lock(folder, doing: str = "written") -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (created) for the block: one job per folder.

    The lock is ``fcntl.flock`` on ``folder/.lock``, which holds the owner's pid; the
    kernel drops it when the process ends, however it ends, so a killed job never leaves
    a folder locked.

    Raises:
        StableplaceError: another process holds the lock ("… is being <doing> by another
            process (pid N)").
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            owner = os.pread(descriptor, 32, 0).decode(errors="replace").strip() or "unknown"
            raise StableplaceError(f"{folder} is being {doing} by another process "
                                   f"(pid {owner}); wait for it or use another folder"
                                   ) from None
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        # Closing the descriptor releases the lock; the file stays (removing it would let
        # a third process lock a new file while a second still waits on the old one).
        os.close(descriptor)

"""One writer at a time: the advisory lock every commit to an archive takes.

A writer holds an exclusive ``fcntl.flock`` on a lock file while it reads what the archive
holds and commits what it adds, so that two writers cannot both copy the same archive, each
append to its copy and rename it over the original (the second rename losing the first
writer's snapshots). Readers take no lock: a commit is an atomic rename, so a reader sees
the archive before or after it, never half of it.

The lock file is ``.<name>.fabric-lock`` beside a single-file archive ``<name>``, and
``.fabric-lock`` inside a parts archive (a directory, :mod:`fabric.io.parts`). It holds the
pid and start time of the process that holds the lock (for the message a waiting writer
prints). The holder removes it before it lets go, and a writer that got the lock checks
that the file it locked is still the one at that path (else it tries again), so a writer
waiting on a removed file never believes it holds the lock. The lock is released when its
holder exits, even by ``kill -9`` (the kernel drops ``flock`` locks with the file
descriptor); the file such a holder leaves is taken over by the next writer.

``flock`` locks are local to a machine on NFS before Linux 2.6.12 and on some network file
systems; on a shared cluster file system run the writers on one node, or write a parts
archive, whose workers commit their own files (each commit is short).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import threading
import time as _time
from collections.abc import Iterator
from pathlib import Path

from ..errors import ArchiveBusy

__all__ = ["LOCK_TIMEOUT", "ArchiveBusy", "archive_lock", "lock_path"]

#: Seconds a second writer waits for the lock before it gives up (``lock_timeout=``).
LOCK_TIMEOUT = 600.0

#: Seconds between two attempts to take the lock.
_POLL = 0.05

#: Locks this process holds: lock file -> (thread id, depth). A writer that already holds
#: the lock (``fabric convert`` around its checkpoints' ``to_archive`` calls) takes it again
#: without waiting on itself; another thread of the process waits like another process.
_held: dict[str, tuple[int, int]] = {}
_held_guard = threading.Lock()


def lock_path(archive: str | os.PathLike) -> Path:
    """The lock file of the archive at ``archive`` (a file, or a parts directory)."""
    archive = Path(archive)
    if archive.is_dir():
        return archive / ".fabric-lock"
    return archive.parent / f".{archive.name}.fabric-lock"


@contextlib.contextmanager
def archive_lock(archive: str | os.PathLike, timeout: float | None = LOCK_TIMEOUT) -> Iterator[Path]:
    """Hold the archive's exclusive writer lock for the ``with`` block.

    Parameters
    ----------
    archive : path-like
        The archive (it need not exist yet; its directory must).
    timeout : float or None
        Seconds to wait for another writer to finish; None waits without limit, 0 fails at
        once if the lock is held.

    Yields
    ------
    pathlib.Path
        The lock file.

    Raises
    ------
    ArchiveBusy
        If another writer still holds the lock after ``timeout`` seconds; the message
        names the archive and the process that holds it.
    """
    path = lock_path(archive)
    key = os.path.realpath(path)
    me = threading.get_ident()
    with _held_guard:
        owner = _held.get(key)
        if owner is not None and owner[0] == me:
            _held[key] = (me, owner[1] + 1)
            reentered = True
        else:
            reentered = False
    if reentered:
        try:
            yield path
        finally:
            with _held_guard:
                _held[key] = (me, _held[key][1] - 1)
                if _held[key][1] == 0:
                    del _held[key]
        return
    fd = _acquire(path, Path(archive), timeout)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} since {_time.strftime('%Y-%m-%d %H:%M:%S %Z')}\n".encode(), 0)
        with _held_guard:
            _held[key] = (me, 1)
        try:
            yield path
        finally:
            with _held_guard:
                _held.pop(key, None)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # before the lock goes: a waiter then finds its file gone and retries
        os.close(fd)  # releases the lock


def _acquire(path: Path, archive: Path, timeout: float | None) -> int:
    """A descriptor of ``path`` locked exclusively, the file still at ``path``."""
    deadline = None if timeout is None else _time.monotonic() + max(float(timeout), 0.0)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
        else:
            if _same_file(fd, path):
                return fd
            os.close(fd)  # the holder removed it before letting go: lock the new one
            continue
        if deadline is not None and _time.monotonic() >= deadline:
            try:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "unknown"
            except OSError:
                holder = "unknown"
            os.close(fd)
            raise ArchiveBusy(
                f"{archive} is being written by another process ({holder}, lock file {path}); waited "
                f"{timeout:g} s for it to finish: try again when it has, or give a longer lock_timeout"
            )
        os.close(fd)
        _time.sleep(_POLL)


def _same_file(fd: int, path: Path) -> bool:
    try:
        here = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (mine.st_dev, mine.st_ino) == (here.st_dev, here.st_ino)

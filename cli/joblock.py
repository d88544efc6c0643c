"""A sweep job's hold on its directory: an exclusive lock for as long as the job runs.

A job locks ``<job dir>/.lock`` (``flock``, exclusive, not waiting) before it looks at its
files, and holds it until it ends. The kernel lets go when the process dies however it dies
(``kill -9``, a cluster's node taking the job back), so a lock is never stale and needs no
clean-up. What tests it:

- a job that finds its directory held does not run (``--resume`` while an earlier launch's
  job still runs: an orphan of a failed launcher, or a second command at once);
- the sweep's summary gives such a job as ``running``, not failed;
- after the launcher returns (or fails), the sweep waits for the jobs still held before it
  sums up, so that no job is left computing unseen.

The file's text says who holds it (pid, host, since when), for the messages. On a shared
filesystem ``flock`` is the filesystem's (NFS takes it as a byte-range lock); where locks are
not supported (no ``fcntl``, or a filesystem that refuses them) jobs run unguarded, as before.
"""

from __future__ import annotations

import errno
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no locks, jobs run unguarded
    fcntl = None  # type: ignore[assignment]

LOCK = ".lock"
HELD = (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)  # another process holds it
WAIT_POLL = 2.0  # [s] between looks at the jobs still held, waiting for them
GRACE_LOOKS = 3  # after a launcher failed: looks with none held before the wait ends
TRIES = 5  # attempts at a job's lock, 50 ms apart, before it is taken as held


def _describe(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", errors="replace").strip()
    except OSError:
        text = ""
    return text or "another process"


@contextmanager
def holding(job_dir: Path) -> Iterator[str | None]:
    """Within: ``job_dir``'s lock held by this process (yields None), or, where another live
    process holds it, who that is (yields its description: do not run the job)."""
    if fcntl is None:
        yield None
        return
    try:
        fd = os.open(job_dir / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:  # cannot even create it: the job's own files will say why
        yield None
        return
    try:
        for attempt in range(TRIES):  # a look by holder() holds it for a moment: try again
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in HELD:
                    yield None  # a filesystem without locks: unguarded
                    return
                if attempt == TRIES - 1:
                    yield _describe(fd)
                    return
                time.sleep(0.05)
        since = time.strftime("%Y-%m-%d %H:%M:%S")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(
                fd, f"pid {os.getpid()} on {socket.gethostname()} since {since}\n".encode(), 0
            )
        except OSError:  # a full disk: the lock holds all the same
            pass
        try:
            yield None
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def holder(job_dir: Path) -> str | None:
    """Who holds ``job_dir``'s lock (a job running in another process), or None."""
    path = job_dir / LOCK
    if fcntl is None or not path.is_file():
        return None
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            return _describe(fd) if exc.errno in HELD else None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def held_jobs(job_dirs: list[Path]) -> dict[Path, str]:
    """The directories among ``job_dirs`` whose job runs in another process, and who runs it."""
    out = {}
    for d in job_dirs:
        who = holder(d)
        if who is not None:
            out[d] = who
    return out

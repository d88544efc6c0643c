"""Robots in chunks over a few threads, for batch kernels called once per step (an
environment's step): no parallel region per step.

The calling thread and its helpers claim chunks of robots one at a time from a shared
counter and run the chunk's compiled kernels (``nogil``: they run side by side). A helper
that another process keeps off its core delays only the chunk it holds: the others go to
whoever is free, so a loaded machine costs the loaded core's share, not a wait at every
step for every thread. Helpers sleep on a condition between calls (no busy-waiting).
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable

MAX_THREADS = 64


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # (not on Linux)
        return os.cpu_count() or 1


class ChunkPool:
    """``map(fn, n)`` calls ``fn(i0, i1)`` over ``[0, n)`` in chunks of ``chunk`` on
    ``threads`` threads (the caller's and ``threads - 1`` helpers); ``threads=1`` calls
    ``fn(0, n)`` in the caller alone. ``close()`` ends the helpers."""

    def __init__(self, threads: int | None = None, chunk: int = 64) -> None:
        if threads is None:
            threads = available_cores()
        if (
            isinstance(threads, bool)
            or not isinstance(threads, int)
            or not 1 <= threads <= MAX_THREADS
        ):
            raise ValueError(
                f"threads must be a whole number in [1, {MAX_THREADS}] (got {threads!r})"
            )
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
            raise ValueError(f"chunk must be a whole number >= 1 (got {chunk!r})")
        self.threads = threads
        self.chunk = chunk
        self._cv = threading.Condition()
        self._job: tuple[Callable[[int, int], None], int, itertools.count[int]] | None = None
        self._generation = 0
        self._busy = 0  # helpers at work on the current call
        self._open = False  # a call is under way (helpers may still join it)
        self._error: BaseException | None = None
        self._closed = False
        self._helpers = [
            threading.Thread(target=self._serve, daemon=True, name=f"ackermann-chunks-{i}")
            for i in range(threads - 1)
        ]
        for helper in self._helpers:
            helper.start()

    def map(self, fn: Callable[[int, int], None], n: int) -> None:
        """``fn(i0, i1)`` over ``[0, n)``; returns when every chunk is done (re-raising the
        first error a chunk raised). Only helpers that joined while there was work are waited
        for: one that wakes late, its core held by another process, finds the call over."""
        if not self._helpers or n <= self.chunk:
            if n > 0:
                fn(0, n)
            return
        job = (fn, n, itertools.count())
        with self._cv:
            self._job, self._error, self._open = job, None, True
            self._generation += 1
            self._cv.notify_all()
        try:
            self._drain(job)
        finally:
            with self._cv:
                self._open = False
                while self._busy:
                    self._cv.wait()
                self._job = None  # (what fn holds is not kept alive by the pool)
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _drain(self, job: tuple[Callable[[int, int], None], int, itertools.count[int]]) -> None:
        fn, n, counter = job
        while True:
            i0 = next(counter) * self.chunk  # (next() of a count is atomic under the GIL)
            if i0 >= n:
                return
            fn(i0, min(n, i0 + self.chunk))

    def _serve(self) -> None:
        seen = 0
        while True:
            with self._cv:
                while self._generation == seen and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                seen, job = self._generation, self._job
                if not self._open or job is None:
                    continue  # woke after the call was over
                self._busy += 1
            try:
                self._drain(job)
            except BaseException as exc:  # noqa: BLE001 (re-raised in the caller)
                with self._cv:
                    self._error = self._error or exc
            finally:
                with self._cv:
                    self._busy -= 1
                    self._cv.notify_all()

    def close(self) -> None:
        """End the helper threads (a later ``map`` runs in the caller alone)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        for helper in self._helpers:
            if helper is not threading.current_thread():  # (a finaliser may run on one)
                helper.join()
        self._helpers = []

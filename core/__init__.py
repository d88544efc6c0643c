"""Pure numerics of ackermann: parameters, dynamics kernels, plant, planner, controller.

The compiled kernels are cached on disk by numba. Numba keys a cache entry on the file of the
decorated function only, so a kernel that calls a function from another module would keep
running stale machine code after that module changed. The cache therefore lives in a folder
named after a hash of all of this package's sources: any change to any core module starts a
fresh cache. (``NUMBA_CACHE_DIR``, if set, is used as the parent folder.)
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from numba.core import config


@functools.cache
def source_hash() -> str:
    """A hash of all of this package's sources (the numerics that produced a result); read
    once per process."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "ackermann"
    )
    return os.path.join(base, f"numba-{source_hash()}")


config.CACHE_DIR = _cache_dir()  # type: ignore[attr-defined]

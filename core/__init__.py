"""Pure numerics of ackermann: parameters, dynamics kernels, plant, planner, controller.

The compiled kernels are cached on disk by numba. Numba keys a cache entry on the file of the
decorated function only, so a kernel that calls a function from another module would keep
running stale machine code after that module changed. The cache of this package's kernels
therefore lives in a folder named after a hash of all of its sources: any change to any core
module starts a fresh cache. ``NUMBA_CACHE_DIR``, if set, is its parent folder (default
``~/.cache/ackermann``). Only the functions of this package are cached there: importing it
leaves numba's own cache settings, and every other package's kernels, as they were. (A
folder that cannot be written falls back to numba's own locations.)
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
from typing import Any

from numba.core import caching

HERE = Path(__file__).resolve().parent


@functools.cache
def source_hash() -> str:
    """A hash of all of this package's sources (the numerics that produced a result); read
    once per process."""
    digest = hashlib.sha1()
    for path in sorted(HERE.rglob("*.py")):
        digest.update(path.relative_to(HERE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@functools.cache
def cache_dir() -> str:
    """The folder of this package's compiled kernels (for these sources)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "ackermann"
    )
    return os.path.join(base, f"numba-{source_hash()}")


# numba's locator of a user-given cache folder (_UserProvidedCacheLocator before numba 0.62)
_USER_LOCATOR: type = getattr(caching, "UserProvidedCacheLocator", None) or getattr(  # noqa: B009
    caching, "_UserProvidedCacheLocator"
)


class CoreCacheLocator(_USER_LOCATOR):  # type: ignore[misc]
    """Numba's cache locator for this package's functions: :func:`cache_dir`. For any other
    function it declines (numba asks its own locators next)."""

    def __init__(self, py_func: Any, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        subpath = self.get_suitable_cache_subpath(py_file)
        self._cache_path = os.path.join(cache_dir(), subpath)

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> CoreCacheLocator | None:
        if not os.path.exists(py_file) or HERE not in Path(py_file).resolve().parents:
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:  # a folder that cannot be written: numba's own locators next
            return None
        return self


# numba asks its locators in order (CacheImpl's list; _CacheImpl in older numba)
_IMPL = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")  # noqa: B009
_LOCATORS: list[type] = _IMPL._locator_classes
if CoreCacheLocator not in _LOCATORS:
    _LOCATORS.insert(0, CoreCacheLocator)

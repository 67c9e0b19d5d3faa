"""numba's decorators, with an on-disk cache that is keyed by the source of EVERY engine kernel module.

numba's ``cache=True`` checks only the timestamp of the file that defines a function; a kernel that inlines
a helper from another file keeps running the stale machine code after that file changes.  Here the cache
directory is named after a hash of all kernel sources (and the numba and Python versions), so editing any
kernel module gives a fresh cache and nothing stale can run.  Import ``njit``/``prange`` from this module in
every kernel module and list the module in ``KERNEL_MODULES`` (a test checks the list is complete).

numba chooses a function's cache location when the decorator runs, so the directory is set only while the
kernel functions are being decorated (this module's ``njit``) and a user's own setting is restored after.

Kernels that allocate nothing are compiled without numba's reference counting (``NO_REFS``): numba counts
a reference, with an atomic instruction, each time code takes a view of an array (a row, an argument, an
array read out of a tuple) and releases it after, and in the bodies' passes these counts cost about a
quarter of a tick.  Such a kernel only reads and writes arrays its caller holds; numba refuses to compile
one that allocates, so the option cannot hide a leak or a dangling array.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

import numba
from numba import prange
from numba.core import config as numba_config

ENGINE_DIR = Path(__file__).resolve().parent
#: Every module of the engine package that defines numba kernels or the constants they freeze (file names
#: in ENGINE_DIR).
KERNEL_MODULES = (
    "codes.py",
    "state.py",
    "rng.py",
    "items.py",
    "pheromones.py",
    "depots.py",
    "counters.py",
    "physics.py",
    "neighbours.py",
    "dynamics.py",
    "cpfa_logic.py",
    "motion_reference.py",
    "bodies.py",
    "nest.py",
    "controller_reference.py",
    "controller_continuous.py",
    "driver.py",
)


#: ``njit`` options of a kernel that allocates nothing: no reference counting (numba's ``_nrt=False``).
NO_REFS = {"cache": True, "_nrt": False}


def kernel_source_hash(directory: Path = ENGINE_DIR, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """sha256 over the kernel sources, the numba version and the Python version (16 hex digits)."""
    digest = hashlib.sha256()
    digest.update(f"numba {numba.__version__} python {sys.version_info[:3]}".encode())
    for name in modules:
        digest.update(name.encode())
        digest.update((Path(directory) / name).read_bytes())
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user) / "llmforage"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "llmforage" / "numba"


STALE_AFTER_S = 7 * 24 * 3600.0


@functools.cache
def kernel_cache_dir() -> Path:
    """This source tree's cache; caches of other kernel sources unused for a week are removed."""
    root = cache_root()
    path = root / kernel_source_hash()
    if root.is_dir():
        now = time.time()
        for other in root.iterdir():
            if other != path and len(other.name) == 16 and now - other.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(other, ignore_errors=True)
    return path


def njit(**options):
    """``numba.njit(**options)``; with ``cache=True`` the cache lives in ``kernel_cache_dir()``.

    Reference counting is on unless the options turn it off (NO_REFS): numba would otherwise compile a
    kernel called from a NO_REFS one without it too, and refuse the kernel if it allocates."""
    options = {"_nrt": True, **options}

    def decorate(fn):
        if not options.get("cache"):
            return numba.njit(**options)(fn)
        previous = numba_config.CACHE_DIR
        numba_config.CACHE_DIR = str(kernel_cache_dir())
        try:
            return numba.njit(**options)(fn)
        finally:
            numba_config.CACHE_DIR = previous

    return decorate


__all__ = ["KERNEL_MODULES", "NO_REFS", "kernel_cache_dir", "kernel_source_hash", "njit", "prange"]

"""Say what the first engine run of an install does: compile the engine's kernels, once, for minutes."""

from __future__ import annotations

from llmforage.cli.common import err
from llmforage.cli.progress import track
from llmforage.config import SimConfig


def ensure_kernels(cfg: SimConfig, *, trials: int = 1, always: bool = False) -> float | None:
    """Before a command's engine work: where this install has not compiled the kernels of a batch of
    ``trials`` trials of ``cfg`` yet, say so, compile them on short trials (a pulsing bar meanwhile) and say
    how long it took; the seconds, or None when they were cached.  ``always``: warm them even when cached
    (the demo, whose clock starts after), saying how long the loading took."""
    from llmforage.experiments.warmup import (
        COMPILE_MINUTES,
        kernel_cache_folder,
        kernels_cached,
        warm_kernels,
    )

    cached = kernels_cached(cfg, trials)
    if cached and not always:
        return None
    if not cached:
        err.print(
            f"compiling the engine's kernels once (about {COMPILE_MINUTES} minutes on 2 cores; later runs "
            f"load them from {kernel_cache_folder().parent}) …",
            markup=False,
            highlight=False,
        )
    with track("compiling the engine's kernels" if not cached else "loading the engine's kernels", None):
        seconds = warm_kernels(cfg, trials)
    err.print(f"engine kernels {'compiled' if not cached else 'loaded from the cache'} in {seconds:.1f} s")
    return seconds

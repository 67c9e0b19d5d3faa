"""The engine's kernels on a fresh install: compiled once (minutes), then loaded from numba's cache.

numba compiles a kernel on its first call and keeps the machine code in ``engine.jit.kernel_cache_dir()``
(one folder per kernel source, so an edited engine compiles afresh).  :func:`kernels_cached` says whether
this install's kernels are there already; :func:`warm_kernels` runs one short trial so that the compiling
(or the loading) happens before a command's clock starts, and says how long it took.
"""

from __future__ import annotations

import time
from pathlib import Path

from llmforage.config import SimConfig

#: What a first compile takes on 2 cores (measured on a fresh checkout), for the message that announces it.
COMPILE_MINUTES = "3 to 5"
#: Simulated seconds of the warm-up trial: every kernel a trial calls runs in its first ticks.
WARM_DURATION_S = 2.0


def kernel_cache_folder() -> Path:
    """Where numba keeps this source tree's engine kernels (its cache root for the kernel sources, and in
    it the folder numba names after the engine's path)."""
    from numba.core.caching import _CacheLocator

    from llmforage.engine.jit import ENGINE_DIR, cache_root, kernel_source_hash

    folder = cache_root() / kernel_source_hash()
    return folder / _CacheLocator.get_suitable_cache_subpath(str(ENGINE_DIR / "jit.py"))


def entry_kernel(cfg: SimConfig, trials: int = 1) -> str:
    """The kernel that drives a batch of ``trials`` trials of ``cfg`` (engine.sim.kernel_choice: trials in
    parallel, or one after another); each is compiled on its first call, with everything it calls."""
    import numba

    from llmforage.engine.sim import kernel_choice

    choice = kernel_choice(int(trials), cfg.trial.robots, numba.get_num_threads(), cfg.controller)
    return "driver.advance_parallel" if choice == "trials" else "driver.advance_serial"


def kernels_cached(cfg: SimConfig | None = None, trials: int = 1) -> bool:
    """Whether numba's cache holds compiled kernels of this engine source (False: the next engine run
    compiles them, for minutes); given ``cfg``, the kernels a batch of ``trials`` of it runs (a batch
    big enough for trials in parallel runs a kernel that one trial never compiles)."""
    folder = kernel_cache_folder()
    if not folder.is_dir():
        return False
    pattern = "*.nbi" if cfg is None else f"{entry_kernel(cfg, trials)}-*.nbi"
    return any(folder.glob(pattern))


def warm_kernels(cfg: SimConfig, trials: int = 1) -> float:
    """Run ``trials`` trials of ``cfg`` for a few simulated seconds, compiling (or loading) every kernel a
    batch of that size uses; the seconds it took."""
    from llmforage import policies
    from llmforage.engine.sim import Simulation

    started = time.perf_counter()
    short = cfg.trial.model_copy(update={"duration": max(WARM_DURATION_S, 2 * cfg.trial.tick), "seed": None})
    trials = max(int(trials), 1)
    Simulation([cfg.model_copy(update={"trial": short})] * trials, list(range(trials))).run(
        policies.build({"kind": "cpfa"})
    )
    return time.perf_counter() - started

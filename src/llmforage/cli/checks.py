"""The option checks every command uses, before any work: ranges, choices, seeds, tick counts, options that
make no sense for the chosen policy, and output files and folders probed for writability.

Each raises :class:`~llmforage.cli.common.UsageError` naming the option, its value and what is allowed;
the command's guard turns it into exit code 2 with nothing written.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import typer

from llmforage.cli.common import UsageError
from llmforage.config import SimConfig

#: All trials of a run are one engine batch in memory (about 60 kB each, more when recorded).
MAX_TRIALS = 10_000
#: Ticks per trial above which a run is refused: at 10 million ticks even one small trial takes hours.
MAX_TICKS = 10_000_000


def shown(number: float) -> str:
    """A bound as a person writes it: 4096, 0.5, 1e+07."""
    whole = isinstance(number, int) or (math.isfinite(number) and float(number).is_integer())
    return str(int(number)) if whole and abs(number) < 1e15 else f"{number:g}"


def check_range(
    name: str, value: float, low: float, high: float, *, low_open: bool = False, unit: str = ""
) -> None:
    """``value`` within [low, high] (or (low, high]) and finite, else a UsageError naming both."""
    inside = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not inside:
        left = "(" if low_open else "["
        raise UsageError(f"{name} = {shown(value)}; allowed {left}{shown(low)}, {shown(high)}]{unit}")


def check_choice(name: str, value: str, allowed: Iterable[str]) -> str:
    """``value`` one of ``allowed``, else a UsageError listing them."""
    allowed = list(allowed)
    if value not in allowed:
        raise UsageError(f"{name} = {value!r}; allowed: {', '.join(allowed)}")
    return value


def check_seed(name: str, seed: int, trials: int = 1) -> None:
    """Seeds ``seed .. seed + trials - 1`` within [0, 2^62]: they are stored as 64-bit integers."""
    from llmforage.config.models import MAX_SEED

    if not 0 <= seed <= MAX_SEED - (trials - 1):
        extra = f" - {trials - 1} (the last trial's seed is seed + trials - 1)" if trials > 1 else ""
        raise UsageError(f"{name} = {seed}; allowed [0, 2^62{extra}]")


def check_ticks(cfg: SimConfig, duration: str = "--duration", tick: str = "--tick") -> None:
    """A trial of at most MAX_TICKS ticks: ``--tick 0.00001`` for 600 s (60 million ticks) is refused with
    the bound rather than left to run for days."""
    ticks = math.ceil(cfg.trial.duration / cfg.trial.tick - 1e-9)
    if ticks > MAX_TICKS:
        least = cfg.trial.duration / MAX_TICKS
        raise UsageError(
            f"{tick} = {cfg.trial.tick:g} s with {duration} = {cfg.trial.duration:g} s makes {ticks:,} ticks "
            f"per trial; allowed at most {MAX_TICKS:,} ({tick} >= {least:.3g} s for this duration)"
        )


def given(ctx: typer.Context, *names: str) -> list[str]:
    """Which of the parameters ``names`` the user gave (on the command line or from the environment), as
    their option names: a default is not an answer."""
    options = {p.name: (p.opts[0] if p.opts else p.name) for p in ctx.command.params}
    sources = [(n, ctx.get_parameter_source(n)) for n in names]
    return [
        options.get(n, n) for n, source in sources if source and source.name in ("COMMANDLINE", "ENVIRONMENT")
    ]


def check_meaningful(ctx: typer.Context, policy: str, options: dict[str, set[str]]) -> None:
    """Refuse options that make no sense for ``policy``: ``options`` maps each parameter to the policies
    that take it (``{"backend": {"llm"}}``)."""
    for name, takers in options.items():
        for option in given(ctx, name):
            if policy not in takers:
                raise UsageError(
                    f"{option}: --policy {policy} takes no {option} (only {', '.join(sorted(takers))} does)"
                )


def check_output(path: Path, suffixes: tuple[str, ...] | None, what: str, option: str = "--out") -> Path:
    """Refuse an output path before any work: a wrong suffix, a folder, an unwritable place."""
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise UsageError(f"{option} {path}: {what} must be a {' or '.join(suffixes)} file")
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder, not a file")
    if path.exists():
        try:
            with path.open("ab"):  # appends nothing: the file stays as it is
                pass
        except OSError as exc:
            why = exc.strerror or exc
            raise UsageError(f"{option} {path}: exists and cannot be written ({why})") from None
    writable_ancestor(path.parent, option, path)
    return path


def check_folder(path: Path, option: str = "--out", files: Iterable[str] = ()) -> Path:
    """An output folder that exists and can be written, or that can be made (nothing is made now); each
    of ``files`` in it, where it exists already, can be overwritten."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file, not a folder")
    writable_ancestor(path, option, path)
    for name in files:
        if (path / name).exists():
            check_output(path / name, None, name, option)
    return path


def writable_ancestor(folder: Path, option: str, path: Path) -> None:
    """The nearest existing folder on the way to ``path`` takes a new file (tried with a temporary file,
    removed at once: permission bits say nothing to root, nor about /proc or a read-only mount)."""
    folder = folder.resolve()
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise UsageError(f"{option} {path}: cannot write under {folder} (a file, not a folder)")
    try:
        handle, probe = tempfile.mkstemp(prefix=".llmforage-", dir=folder)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write under {folder} ({exc.strerror or exc})") from None
    os.close(handle)
    os.unlink(probe)

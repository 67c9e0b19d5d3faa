"""The commands' progress bars (one factory): on stderr, gone when done, off with ``--json``."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from llmforage.cli.common import err


def progress_bar(enabled: bool = True, *, unit: str | None = None) -> Progress:
    """A bar with elapsed time and ETA; with ``unit``, done / total of that unit and the task's ``failed``
    field instead of a percentage."""
    if unit is None:
        middle = [TextColumn("{task.percentage:>5.1f}%")]
    else:
        middle = [MofNCompleteColumn(), TextColumn(f"{unit} · {{task.fields[failed]}} failed")]
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        *middle,
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=not enabled,
    )


@contextmanager
def track(
    description: str,
    total: float | None = 1.0,
    *,
    enabled: bool = True,
    unit: str | None = None,
    **fields: Any,
) -> Iterator[Callable[..., None]]:
    """``with track("GA", 10) as update: update(completed=3)``: one task on a fresh bar (``total`` None: a
    bar that pulses until the work ends)."""
    if unit is not None:
        fields.setdefault("failed", 0)
    with progress_bar(enabled, unit=unit) as bar:
        task = bar.add_task(description, total=total, **fields)
        yield functools.partial(bar.update, task)

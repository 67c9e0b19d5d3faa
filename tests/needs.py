"""What a test needs from the machine: a skip on a developer's machine that lacks it, a failure under CI.

`make test` installs everything these tests need (the dev extra, the embedded model, Debian's chromium and
nodejs), and .ci/run sets ``CI``; there a missing piece is a broken set-up, not a reason to test less, so
it fails the test instead of skipping it.
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

UNDER_CI = bool(os.environ.get("CI"))


def missing(reason: str) -> None:
    """Skip with ``reason``, or fail under CI."""
    if UNDER_CI:
        pytest.fail(f"{reason} (CI is set, and `make test` installs it)", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def need_module(name: str, reason: str) -> ModuleType:
    """``import name``, or skip (fail under CI) with ``reason``."""
    try:
        return importlib.import_module(name)
    except ImportError as error:
        missing(f"{reason}: {error}")
        raise  # not reached


def need_program(name: str, reason: str) -> str:
    """The path of program ``name`` on PATH, or skip (fail under CI) with ``reason``."""
    found = shutil.which(name)
    if found is None:
        missing(f"{name} is not installed: {reason}")
    return str(found)


def need_file(path: str | Path, reason: str) -> Path:
    if not Path(path).is_file():
        missing(f"no {path}: {reason}")
    return Path(path)


def interruptible() -> None:
    """``preexec_fn`` of a command a test stops with Ctrl-C (SIGINT): the signal's default action, whatever
    this process inherited.  A shell without job control starts a background job with SIGINT ignored, and
    Python then never raises KeyboardInterrupt in the child, so a test run from such a job (a CI runner's
    background step) would see the command finish instead of stop."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_when(
    proc: subprocess.Popen,
    ready: Callable[[], bool],
    sig: int,
    what: str,
    *,
    wait_s: float = 300.0,
    poll_s: float = 0.05,
    end_s: float = 120.0,
) -> tuple[str, str]:
    """Wait (up to ``wait_s``) until ``ready()`` or the command ends, require it still running ("``what``
    ended before it could be stopped"), send it ``sig`` and return its (stdout, stderr); a command still
    alive after that is killed, so no test leaves one behind."""
    try:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and proc.poll() is None and not ready():
            time.sleep(poll_s)
        assert proc.poll() is None, f"{what} ended before it could be stopped"
        proc.send_signal(sig)
        return proc.communicate(timeout=end_s)
    finally:
        if proc.poll() is None:
            proc.kill()

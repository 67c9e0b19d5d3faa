"""What every command shares: the consoles, the exit codes, and how a user error becomes one message.

Bad input (an unknown key, a value out of range, a layout that cannot fit, an unknown policy or backend, a
recording or decision log that does not load or does not belong together, an output path that cannot be
written) prints one clear message naming the value and its allowed range, exits with code 2 and writes
nothing: every check comes before any work.  Exit codes:

- 2 (:data:`EXIT_USAGE`): bad input;
- 3 (:data:`EXIT_ENDPOINT`): the model's endpoint failed its preflight (unreachable, not
  OpenAI-compatible, refusing every structured-output mode), or the circuit breaker stopped a run whose
  calls got no answers (the decision log and the counts so far are written);
- 130 / 143 (:data:`EXIT_SIGNAL`): stopped by Ctrl-C / SIGTERM (the decision log and the counts so far
  are written).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape

from llmforage.config import ConfigError, SimConfig, format_validation_error
from llmforage.world.layout import LayoutError

out = Console()
err = Console(stderr=True, soft_wrap=True)

EXIT_USAGE = 2
EXIT_ENDPOINT = 3
EXIT_SIGNAL = {"SIGINT": 130, "SIGTERM": 143}

T = TypeVar("T")


class UsageError(ValueError):
    """Bad command-line input that is not a config field (a latency spec, a missing file)."""


def user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input (exit 2), from every layer the commands use."""
    from llmforage.experiments.store import StoreMismatchError
    from llmforage.llm.base import BackendConfigError
    from llmforage.policies.replay import ReplayMismatchError
    from llmforage.tuning.ga import CheckpointError

    return (
        ConfigError,
        LayoutError,
        UsageError,
        ValidationError,
        StoreMismatchError,
        BackendConfigError,
        ReplayMismatchError,
        CheckpointError,
    )


def fail(message: str, code: int = EXIT_USAGE) -> None:
    """Print ``message`` as the one error line on stderr and exit with ``code``."""
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code=code)


def guarded(command: Callable[[], T]) -> T | None:
    """Run a command's work; user errors become one message and exit code 2, an LLM endpoint that cannot
    serve the run exit code 3."""
    from llmforage.llm.base import CircuitOpenError, EndpointError

    try:
        return command()
    except user_errors() as exc:
        if isinstance(exc, ValidationError):
            fail(format_validation_error(exc, SimConfig))
        fail(str(exc))
    except EndpointError as exc:
        fail(f"LLM endpoint: {exc}", EXIT_ENDPOINT)
    except CircuitOpenError as exc:
        fail(str(exc), EXIT_ENDPOINT)
    return None


def say(text: str, console: Console = out) -> None:
    """Print text as it is (paths, model names: no markup, no highlighting)."""
    console.print(text, markup=False, highlight=False)

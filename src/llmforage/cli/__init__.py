"""The ``llmforage`` command line (typer): run, layout, animate, snapshots, view, tune, learn, sweep, report,
teamsize, scaling, export, probe, demo, version.

One module per command group -- :mod:`~llmforage.cli.run` (run, layout, probe),
:mod:`~llmforage.cli.pictures` (animate, snapshots, view), :mod:`~llmforage.cli.tune`,
:mod:`~llmforage.cli.learn`, :mod:`~llmforage.cli.sweep` (sweep, report, export),
:mod:`~llmforage.cli.teamsize`, :mod:`~llmforage.cli.scaling`, :mod:`~llmforage.cli.demo` -- over what
they share:
:mod:`~llmforage.cli.common` (consoles, exit codes, the guard that turns bad input into exit code 2),
:mod:`~llmforage.cli.checks` (every option check, before any work), :mod:`~llmforage.cli.config` and
:mod:`~llmforage.cli.policy` (a configuration and a policy from the options), :mod:`~llmforage.cli.progress`
(the progress bars), :mod:`~llmforage.cli.kernels` (the first run's compile, said) and
:mod:`~llmforage.cli.render` (the printers).
"""

from __future__ import annotations

import typer

from llmforage import __version__
from llmforage.cli import demo, learn, pictures, run, scaling, sweep, teamsize, tune
from llmforage.cli.common import EXIT_ENDPOINT, EXIT_SIGNAL, EXIT_USAGE, UsageError, err, out
from llmforage.cli.config import DEFAULT_PARAMS
from llmforage.cli.render import print_llm_metrics

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="llmforage: decentralized swarm foraging with CPFA, GA-tuned CPFA and LLM-Foraging.",
)


def version() -> None:
    """Print the llmforage version."""
    out.print(__version__)


#: The commands in the order ``llmforage --help`` lists them.
COMMANDS = (
    run.run, run.layout, pictures.animate, pictures.snapshots, pictures.view, tune.tune, learn.learn,
    sweep.sweep, sweep.report, teamsize.teamsize, scaling.scaling, sweep.export, run.probe, demo.demo,
    version,
)  # fmt: skip
for command in COMMANDS:
    app.command()(command)


def main() -> None:  # the console-script entry point
    app()


__all__ = [
    "DEFAULT_PARAMS",
    "EXIT_ENDPOINT",
    "EXIT_SIGNAL",
    "EXIT_USAGE",
    "UsageError",
    "app",
    "err",
    "main",
    "out",
    "print_llm_metrics",
]

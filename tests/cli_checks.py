"""What every command's bad input must do (llmforage.cli.common: one message naming the option, exit code
2, nothing written, nothing on stdout), shared by the command-line tests."""

from __future__ import annotations

from pathlib import Path


def assert_refused(result, needle: str, *never_written: Path) -> None:
    """``result`` (a typer CliRunner result) failed with exit code 2, said ``needle`` on stderr, printed
    nothing on stdout and wrote none of ``never_written``."""
    assert result.exit_code == 2, result.output
    assert needle in result.stderr
    assert result.stdout == ""
    for path in never_written:
        assert not path.exists(), path

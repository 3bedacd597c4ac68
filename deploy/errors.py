"""The run layer's error types, shared by the launcher, the experiment sweep, the CLI and the API.

They live here, below every command, so that a sub-command module never imports the command line to
raise one (the top layer imports down, never the other way).
"""

from __future__ import annotations

__all__ = ["CliError", "LaunchError"]


class CliError(Exception):
    """A user error: the ``trustpatrol`` command prints it as one line and exits with code 2."""


class LaunchError(RuntimeError):
    """A multi-process run that could not start or did not end well; the message names the process."""

"""The one exception the fallback ``ros2`` commands raise for user errors."""
from __future__ import annotations


class CliError(Exception):
    """A user-facing failure: ``str()`` is printed to stderr and ``status`` is the exit status.

    Args:
        message: what went wrong and, where possible, what to do about it.
        status: the process exit status (1: the command failed, 2: bad usage).
    """

    def __init__(self, message: str, status: int = 1) -> None:
        super().__init__(message)
        self.status = status

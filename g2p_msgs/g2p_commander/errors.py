"""What :class:`g2p_commander.Commander` raises."""
from __future__ import annotations


class CommanderError(RuntimeError):
    """Base of the commander's errors; ``str()`` says what went wrong and what to do."""


class RefusedError(CommanderError):
    """A node refused a request: a goal rejected, a job that failed, a parameter value refused.

    Attributes:
        node_message: the node's own reason, as it gave it (or logged it).
    """

    def __init__(self, message: str, node_message: str = "") -> None:
        super().__init__(message)
        self.node_message = node_message or message


class CommanderTimeoutError(CommanderError, TimeoutError):
    """Something did not appear or answer within its timeout."""

"""Run the DAQ side and a client on this machine: for tests, benchmarks and HIL scripts.

Only loopback addresses (127.0.0.1) are ever used.
"""
from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator

from quad_hw_bridge import daq_config
from quad_hw_bridge.daq_config import DaqServerConfig
from quad_hw_bridge.daq_core import DaqServer
from quad_hw_bridge.daq_server_node import backend_factory


def free_tcp_endpoint() -> str:
    """A ``tcp://127.0.0.1:PORT`` address whose port was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def loopback_config(**overrides) -> DaqServerConfig:
    """A validated DAQ configuration on two free loopback ports (sim backend by default)."""
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    while command == state:
        command = free_tcp_endpoint()
    return daq_config.build({"state_endpoint": state, "command_endpoint": command, **overrides})


@contextlib.contextmanager
def server_thread(cfg: DaqServerConfig) -> Iterator[DaqServer]:
    """A DAQ server running in a thread of this process; stopped (motors zero) on exit.

    Raises:
        RuntimeError: if the loop died with an error (re-raised on exit).
    """
    server = DaqServer(cfg, backend_factory(cfg))
    errors: list[BaseException] = []

    def run() -> None:
        try:
            server.run()
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=run, name="daq_server", daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(10.0)
        if errors:
            raise RuntimeError(f"DAQ loop died: {errors[0]!r}") from errors[0]

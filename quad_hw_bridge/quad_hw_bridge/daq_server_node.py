"""``daq_server``: the DAQ-side program, with or without ROS.

With ROS (``ros2 run quad_hw_bridge daq_server --ros-args -p backend:=sim``): a node that
declares every setting of :class:`~quad_hw_bridge.daq_config.DaqServerConfig` as a
read-only parameter and runs the loop in a thread.

Without ROS (the DAQ computer may have none)::

    python -m quad_hw_bridge.daq_server_node --backend sim
    python -m quad_hw_bridge.daq_server_node --backend nidaqmx --params-file config/daq_nidaqmx.yaml \\
        --set watchdog_timeout=0.05

Both read the same params file. Started with no arguments, the program runs as a ROS node
when rclpy is importable, else standalone. SIGINT or SIGTERM stop it (motors to zero);
SIGUSR1 latches the e-stop from the DAQ side (standalone mode).
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable

from quad_hw_bridge import daq_config
from quad_hw_bridge.daq_backend import DaqBackend, DaqBackendError
from quad_hw_bridge.daq_config import DaqServerConfig
from quad_hw_bridge.daq_core import DaqServer


def backend_factory(cfg: DaqServerConfig) -> Callable[[float], DaqBackend]:
    """The backend the configuration names, built when the loop starts."""

    def make(t0_s: float) -> DaqBackend:
        if cfg.backend == "sim":
            from quad_hw_bridge.sim_backend import SimBackend

            return SimBackend(cfg, t0_s)
        from quad_hw_bridge.nidaqmx_backend import NidaqmxBackend

        return NidaqmxBackend(cfg)

    return make


LOG_FORMAT = "[%(levelname)s] [%(created).6f] [daq_server]: %(message)s"
"""Log lines as ROS 2 prints them: level, wall time in seconds since the epoch, name."""


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), stream=sys.stderr, format=LOG_FORMAT)


def parse_standalone(argv: list[str]) -> DaqServerConfig:
    """The configuration from command-line options (standalone mode).

    Raises:
        SystemExit: on bad options (argparse), with a message.
        ValueError, FileNotFoundError: on a bad params file or setting.
    """
    p = argparse.ArgumentParser(prog="daq_server", description="DAQ side of the G2P robot link (no ROS needed).")
    p.add_argument("--backend", choices=daq_config.BACKENDS, help="sim or nidaqmx (default: from the file, else sim)")
    p.add_argument("--params-file", help="a ROS params file with a 'daq_server: ros__parameters:' block")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override one setting, e.g. --set control_rate=500 (repeatable)")
    p.add_argument("--no-ros", action="store_true", help="run standalone even if rclpy is importable")
    p.add_argument("--log-level", default="info")
    args = p.parse_args(argv)
    _setup_logging(args.log_level)
    overrides = daq_config.load_params_file(args.params_file) if args.params_file else {}
    overrides.update(daq_config.parse_set(args.set))
    if args.backend:
        overrides["backend"] = args.backend
    return daq_config.build(overrides)


def run_standalone(cfg: DaqServerConfig) -> int:
    """Run the loop in this thread until SIGINT/SIGTERM; return the exit status."""
    try:
        server = DaqServer(cfg, backend_factory(cfg))
    except (DaqBackendError, ValueError, OSError) as exc:
        logging.getLogger("quad_hw_bridge.daq").error("cannot start: %s", exc)
        return 2
    signal.signal(signal.SIGINT, lambda *_: server.stop())
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    signal.signal(signal.SIGUSR1, lambda *_: server.engage_estop("SIGUSR1"))
    server.run()
    return 0


def run_ros(argv: list[str]) -> int:
    """Run as the ROS node ``daq_server`` (settings from ROS parameters)."""
    from rclpy.node import Node

    from g2p_common.node_main import run_node
    from g2p_common.params import ParamBinder

    _setup_logging("info")

    class DaqServerNode(Node):
        """Thin wrapper: parameters in, the DAQ loop in a thread."""

        def __init__(self) -> None:
            super().__init__("daq_server")
            self.params = ParamBinder(self, DaqServerConfig(), validate=daq_config.validate)
            cfg = self.params.config
            try:
                self.server = DaqServer(cfg, backend_factory(cfg))
            except (DaqBackendError, OSError) as exc:
                raise ValueError(f"daq_server cannot start: {exc}") from exc
            self.failed = False
            self._thread = threading.Thread(target=self._run, name="daq_loop", daemon=True)
            self._thread.start()

        def _run(self) -> None:
            try:
                self.server.run()
            except Exception as exc:  # the loop died: say why and bring the node down
                self.failed = True
                self.get_logger().fatal(f"DAQ loop stopped: {type(exc).__name__}: {exc}")
                self.context.try_shutdown()

        def close(self) -> None:
            self.server.stop()
            self._thread.join(5.0)

    node_holder: list[DaqServerNode] = []

    def make() -> DaqServerNode:
        node_holder.append(DaqServerNode())
        return node_holder[0]

    status = run_node(make, args=argv)
    if node_holder and node_holder[0].failed:
        return 1
    return status


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run quad_hw_bridge daq_server`` and ``python -m``."""
    argv = list(sys.argv if argv is None else argv)
    rest = argv[1:]
    use_ros = "--ros-args" in rest or not rest
    if use_ros:
        try:
            import rclpy  # noqa: F401
        except ImportError:
            use_ros = False
    if use_ros and "--no-ros" not in rest:
        return run_ros(argv)
    try:
        cfg = parse_standalone([a for a in rest if a != "--ros-args"])
    except (ValueError, FileNotFoundError) as exc:
        print(f"[ERROR] [daq_server] {exc}", file=sys.stderr)
        return 2
    return run_standalone(cfg)


if __name__ == "__main__":
    sys.exit(main())

"""Per-message cost of the executor the nodes spin on: a ping-pong between two nodes in one process.

Node ``ping`` publishes a number on /bench/ping; node ``pong`` answers it on /bench/pong; the
answer triggers the next ping. Both nodes are on one executor, as the nodes of ``g2p_stack``
are, so every round trip is two deliveries through DDS inside the process and two callbacks.
Prints round trips per second and microseconds per callback for:

- ``slices``: ``g2p_common.executor.SlicedEventsExecutor`` as it is (the C++ loop runs all
  callbacks of a slice before returning to Python);
- ``spin_once``: the same EventsExecutor driven by one ``spin_once`` per callback (how
  SlicedEventsExecutor spun before), for comparison.

    python bench/bench_executor.py --seconds 5 --repeat 3
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=5.0, help="length of each measurement (wall s)")
    p.add_argument("--repeat", type=int, default=3, help="measurements per executor, alternating")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")) or 97)
    p.add_argument("--one", choices=("slices", "spin_once"), help=argparse.SUPPRESS)  # one measurement, this process
    return p.parse_args()


def _run(mode: str, seconds: float) -> float:
    """Round trips per wall second with executor ``mode``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Int64

    from g2p_common.executor import SlicedEventsExecutor

    rclpy.init()
    context = rclpy.get_default_context()  # SlicedEventsExecutor's EventsExecutor uses the default context
    ping = rclpy.create_node("bench_ping", context=context)
    pong = rclpy.create_node("bench_pong", context=context)
    ping_pub = ping.create_publisher(Int64, "/bench/ping", 10)
    pong_pub = pong.create_publisher(Int64, "/bench/pong", 10)
    count = [0]
    stop_at = [0.0]
    done = threading.Event()

    def on_ping(msg: Int64) -> None:
        pong_pub.publish(msg)

    def on_pong(msg: Int64) -> None:
        count[0] += 1
        if time.monotonic() >= stop_at[0]:
            done.set()
            return
        msg.data += 1
        ping_pub.publish(msg)

    pong.create_subscription(Int64, "/bench/ping", on_ping, 10)
    ping.create_subscription(Int64, "/bench/pong", on_pong, 10)
    # Wait for discovery inside the process before timing.
    t_wait = time.monotonic() + 10.0
    while (ping_pub.get_subscription_count() == 0 or pong_pub.get_subscription_count() == 0) \
            and time.monotonic() < t_wait:
        time.sleep(0.01)
    if mode == "slices":
        executor = SlicedEventsExecutor()
    else:
        executor = _OneCallbackPerSpin(EventsExecutor(context=context), context)
    executor.add_node(ping)
    executor.add_node(pong)
    threading.Thread(target=lambda: (done.wait(), context.try_shutdown()), daemon=True).start()
    stop_at[0] = time.monotonic() + seconds
    t0 = time.monotonic()
    ping_pub.publish(Int64(data=0))
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    wall = time.monotonic() - t0
    executor.shutdown()
    ping.destroy_node()
    pong.destroy_node()
    return count[0] / wall


class _OneCallbackPerSpin:
    """How SlicedEventsExecutor spun before: ``spin_once`` (one callback) per Python loop turn."""

    def __init__(self, executor, context) -> None:
        self._executor, self._context = executor, context

    def add_node(self, node) -> None:
        self._executor.add_node(node)

    def spin(self) -> None:
        while self._context.ok():
            self._executor.spin_once(timeout_sec=0.1)

    def shutdown(self) -> None:
        self._executor.shutdown()


def main() -> int:
    args = _parse()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.one:
        print(_run(args.one, args.seconds))
        return 0
    # Each measurement in a fresh process (the default context is initialised once per process).
    results: dict[str, list[float]] = {"slices": [], "spin_once": []}
    for _ in range(args.repeat):
        for mode in results:
            out = subprocess.run([sys.executable, __file__, "--one", mode, "--seconds", str(args.seconds),
                                  "--domain", str(args.domain)], capture_output=True, text=True, timeout=120,
                                 check=True)
            results[mode].append(float(out.stdout.strip().splitlines()[-1]))
    print(f"load average {os.getloadavg()[0]:.2f}")
    for mode, rates in results.items():
        per_cb = [1e6 / (2 * r) for r in rates]
        print(f"{mode:9s}: round trips/s {', '.join(f'{r:.0f}' for r in rates)}; "
              f"us per callback {', '.join(f'{u:.1f}' for u in per_cb)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Entry point of the fallback ``ros2``: ``python -m g2p_common.ros2cli <command> ...``.

If a real ros2cli is on PATH (a full ROS 2 install), the command line goes to it unchanged,
unless ``G2P_ROS2_FALLBACK=1`` asks for the fallback.

The process ends with ``os._exit`` once the command is done and its output flushed: the
command has already shut its ROS context down, and the interpreter's own teardown of the
rclpy and Fast DDS libraries would add about 0.5 s to every invocation (measured here).
"""
from __future__ import annotations

import os
import sys

from g2p_common.ros2cli import FORCE_FALLBACK_ENV, find_real_ros2, main


def _finish(status: int) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, OSError):
            pass
    os._exit(status)


if __name__ == "__main__":
    if not os.environ.get(FORCE_FALLBACK_ENV):
        real = find_real_ros2()
        if real is not None:
            os.execv(real, [real, *sys.argv[1:]])
    _finish(main())

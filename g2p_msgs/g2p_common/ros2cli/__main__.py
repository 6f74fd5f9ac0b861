"""Entry point of the fallback ``ros2``: ``python -m g2p_common.ros2cli <command> ...``.

If a real ros2cli is on PATH (a full ROS 2 install), the command line goes to it unchanged,
unless ``G2P_ROS2_FALLBACK=1`` asks for the fallback.
"""
from __future__ import annotations

import os
import sys

from g2p_common.ros2cli import FORCE_FALLBACK_ENV, find_real_ros2, main

if __name__ == "__main__":
    if not os.environ.get(FORCE_FALLBACK_ENV):
        real = find_real_ros2()
        if real is not None:
            os.execv(real, [real, *sys.argv[1:]])
    sys.exit(main())

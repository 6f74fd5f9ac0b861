"""QoS profiles chosen once for the whole graph.

- CONTROL: the per-tick streams (joint states, tendon state, activation, motor command,
  desired kinematics). Reliable, because in lockstep a lost message stalls a tick until its
  timeout. The history is deep (10 s at 100 Hz) because a reliable writer forgets samples
  that fall out of its history before every reader acknowledged them: a recorder that lags for
  a moment on a loaded machine must still get every tick. (In lockstep no controller can fall
  more than a tick behind: the driver waits for each tick's command.)
- LATCHED: configuration that a late joiner must still get (the task's cycle): reliable,
  transient local, depth 1.
- EVENTS: rare messages that must not be lost (trial results): reliable, deeper history.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

EVENTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

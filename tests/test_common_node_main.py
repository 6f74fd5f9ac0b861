"""run_node: how a node process ends when it is stopped (while starting or later) or refused while starting.

Each case runs in its own Python process (rclpy's signal handlers are process-wide) and
checks its exit status and what it printed.
"""
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A node whose construction is interrupted half-way, by a Ctrl-C that the constructor swallows
# (a call that does not let the KeyboardInterrupt out; here on purpose). The constructor goes on
# to the end; the stop asked for still holds, so the node never spins and the process ends.
_INTERRUPTED = textwrap.dedent("""
    import os, signal, sys, time
    from rclpy.node import Node
    from std_msgs.msg import Empty
    from g2p_common.node_main import run_node

    class Slow(Node):
        def __init__(self):
            super().__init__("slow_start")
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.2)
            except KeyboardInterrupt:
                print("interrupted", flush=True)
            self.create_publisher(Empty, "probe", 1)
            self.create_timer(0.01, lambda: print("spun", flush=True))
            print("built", flush=True)

        def close(self):
            print("closed", flush=True)

    sys.exit(run_node(Slow))
""")

# Ctrl-C as the constructor returns: the context goes down while the node is being added and
# spun (the executor was built before the node, so no half-built executor is left behind).
_INTERRUPTED_LATE = textwrap.dedent("""
    import os, signal, sys
    from rclpy.node import Node
    from g2p_common.node_main import run_node

    class Quick(Node):
        def __init__(self):
            super().__init__("quick_start")
            try:
                os.kill(os.getpid(), signal.SIGINT)
            except KeyboardInterrupt:
                pass
            print("built", flush=True)

    sys.exit(run_node(Quick))
""")


def _raising(exc: str) -> str:
    """A node process whose constructor raises ``exc`` (Python source)."""
    return textwrap.dedent(f"""
        import sys
        from rclpy.node import Node
        from g2p_common.node_main import run_node

        class Starting(Node):
            def __init__(self):
                super().__init__("starting")
                raise {exc}

        sys.exit(run_node(Starting))
    """)


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


@pytest.mark.ros
@pytest.mark.usefixtures("ros_domain")
def test_ctrl_c_while_a_node_starts_ends_quietly():
    done = _run(_INTERRUPTED)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stdout.split() == ["interrupted", "built", "closed"]  # never spun


@pytest.mark.ros
@pytest.mark.usefixtures("ros_domain")
def test_ctrl_c_as_a_node_finishes_starting_ends_quietly():
    done = _run(_INTERRUPTED_LATE)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr


@pytest.mark.ros
@pytest.mark.usefixtures("ros_domain")
def test_bad_setting_is_one_line_and_status_2():
    done = _run(_raising('ValueError("period must be > 0 s, got -1.0")'))
    assert done.returncode == 2
    assert "[ERROR] period must be > 0 s, got -1.0" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.ros
@pytest.mark.usefixtures("ros_domain")
def test_other_errors_while_starting_still_show_their_traceback():
    done = _run(_raising('RuntimeError("a bug, not a bad setting")'))
    assert done.returncode == 1
    assert "RuntimeError: a bug, not a bad setting" in done.stderr
    assert "Traceback" in done.stderr


# A node that logs from a timer until it is stopped, then logs again at every stage of the stop.
_STOPPED = textwrap.dedent("""
    import sys
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Empty
    from g2p_common.node_main import run_node

    class Busy(Node):
        def __init__(self):
            super().__init__("busy")
            self.pub = self.create_publisher(Empty, "probe", 1)
            self.create_timer(0.01, lambda: self.get_logger().info("tick", throttle_duration_sec=0.5))
            print("ready", flush=True)

        def before_shutdown(self):
            self.pub.publish(Empty())  # the graph is still up
            self.get_logger().info(f"before shutdown, context ok: {self.context.ok()}")

        def close(self):
            self.get_logger().info(f"closing, context ok: {self.context.ok()}")

    sys.exit(run_node(Busy))
""")


@pytest.mark.ros
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.usefixtures("ros_domain")
def test_a_signal_stops_in_order_without_rosout_warnings(signum):
    proc = subprocess.Popen([sys.executable, "-c", _STOPPED], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, err
    assert "before shutdown, context ok: True" in err
    assert "closing, context ok: False" in err
    assert err.index("before shutdown") < err.index("closing")
    for bad in ("Failed to publish log message to rosout", "Traceback", "FATAL", "Exception ignored"):
        assert bad not in err, err

"""run_node: how a node process ends when it is stopped or refused while starting.

Each case runs in its own Python process (rclpy's signal handlers are process-wide) and
checks its exit status and what it printed.
"""
import subprocess
import sys
import textwrap

import pytest

# A node whose construction is interrupted half-way. Ctrl-C arrives while the constructor is
# inside a call that does not let the KeyboardInterrupt out (here swallowed on purpose, to reach
# this path every time), rclpy's own handler has shut the context down (it does so from a thread
# of its own, so the constructor waits for that), and the constructor goes on to create a
# publisher on the dead context, which raises RCLError.
_INTERRUPTED = textwrap.dedent("""
    import os, signal, sys, time
    import rclpy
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
                pass
            t0 = time.monotonic()
            while rclpy.ok() and time.monotonic() - t0 < 20:
                time.sleep(0.01)
            print("context down" if not rclpy.ok() else "context still up", flush=True)
            self.create_publisher(Empty, "probe", 1)
            print("built", flush=True)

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


@pytest.mark.usefixtures("ros_domain")
def test_ctrl_c_while_a_node_starts_ends_quietly():
    done = _run(_INTERRUPTED)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert "context down" in done.stdout  # the case under test: a publisher on a dead context
    assert "built" not in done.stdout  # it never got past the dead context


@pytest.mark.usefixtures("ros_domain")
def test_ctrl_c_as_a_node_finishes_starting_ends_quietly():
    done = _run(_INTERRUPTED_LATE)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr


@pytest.mark.usefixtures("ros_domain")
def test_bad_setting_is_one_line_and_status_2():
    done = _run(_raising('ValueError("period must be > 0 s, got -1.0")'))
    assert done.returncode == 2
    assert "[ERROR] period must be > 0 s, got -1.0" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.usefixtures("ros_domain")
def test_other_errors_while_starting_still_show_their_traceback():
    done = _run(_raising('RuntimeError("a bug, not a bad setting")'))
    assert done.returncode == 1
    assert "RuntimeError: a bug, not a bad setting" in done.stderr
    assert "Traceback" in done.stderr

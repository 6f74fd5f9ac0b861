"""Real-time settings of the loop threads (quad_hw_bridge.realtime) and the DAQ side with them
granted and refused: the priority the OS gives, the deadline wait, and a daq_server that the OS
refuses SCHED_FIFO (no CAP_SYS_NICE) still running, with the refusal logged."""
from __future__ import annotations

import gc
import os
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zmq

from quad_hw_bridge import daq_config
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import loopback_config, server_thread
from quad_hw_bridge.protocol import Counter
from quad_hw_bridge.realtime import (
    RealtimeRequest,
    apply_realtime,
    fifo_refusal,
    realtime_context,
    release_realtime,
    wait_until,
)

FIFO_OK = fifo_refusal(10) is None
needs_fifo = pytest.mark.skipif(not FIFO_OK, reason="this machine refuses SCHED_FIFO to this process")


def _in_thread(fn):
    """Run ``fn`` in a fresh thread (so the test's own thread keeps its policy); return its result."""
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(30)
    return out[0]


@needs_fifo
def test_a_granted_priority_is_in_force_and_released():
    def body():
        st = apply_realtime(RealtimeRequest(priority=20, gc_freeze=True), "test")
        policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
        during = (policy, os.sched_getparam(0).sched_priority, gc.isenabled())
        st.collect()
        release_realtime(st)
        return st, during, os.sched_getscheduler(0), gc.isenabled()

    st, during, after_policy, after_gc = _in_thread(body)
    assert st.refused == [] and "SCHED_FIFO 20" in st.applied and "gc frozen" in st.applied
    assert during == (os.SCHED_FIFO, 20, False)
    assert after_policy == os.SCHED_OTHER and after_gc
    assert st.collections == 1


def test_a_cpu_that_does_not_exist_is_refused_not_raised():
    st = _in_thread(lambda: apply_realtime(RealtimeRequest(cpu=4096), "test"))
    assert len(st.refused) == 1 and "CPU affinity 4096" in st.refused[0]
    assert "REFUSED (1)" in st.summary()


@needs_fifo
def test_zeromq_io_threads_get_the_priority():
    ctx, refused = realtime_context(15)
    try:
        sock = ctx.socket(zmq.PUB)  # starts the I/O threads
        sock.bind("tcp://127.0.0.1:0")
        time.sleep(0.05)
        io = [int(t) for t in os.listdir("/proc/self/task")
              if open(f"/proc/self/task/{t}/comm").read().startswith("ZMQbg/IO")]
        assert refused == [] and io
        assert all(os.sched_getscheduler(t) == os.SCHED_FIFO and os.sched_getparam(t).sched_priority == 15
                   for t in io)
        sock.close(0)
    finally:
        ctx.term()


def test_wait_until_never_returns_before_the_deadline_and_wakes_on_a_frame():
    ctx = zmq.Context()
    pull, push = ctx.socket(zmq.PULL), ctx.socket(zmq.PUSH)
    try:
        port = pull.bind_to_random_port("tcp://127.0.0.1")
        push.connect(f"tcp://127.0.0.1:{port}")
        poller = zmq.Poller()
        poller.register(pull, zmq.POLLIN)
        for busy_ns in (0, 300_000):
            for _ in range(20):
                deadline = time.monotonic_ns() + 2_700_000
                events: dict = {}
                while not events and time.monotonic_ns() < deadline:
                    events = wait_until(poller, deadline, busy_ns)
                assert not events and time.monotonic_ns() >= deadline
        push.send(b"x")
        t0 = time.monotonic_ns()
        events = {}
        while not events and time.monotonic_ns() - t0 < 5e9:
            events = wait_until(poller, t0 + 5_000_000_000, 300_000)
        assert pull in events and pull.recv() == b"x"
        assert time.monotonic_ns() - t0 < 2e9  # woken by the frame, not by the 5 s deadline
    finally:
        pull.close(0)
        push.close(0)
        ctx.term()


def test_settings_are_checked():
    with pytest.raises(ValueError, match="rt_priority"):
        daq_config.build({"rt_priority": 100})
    with pytest.raises(ValueError, match="rt_cpu"):
        daq_config.build({"rt_cpu": -2})
    with pytest.raises(ValueError, match="busy_wait"):
        daq_config.build({"busy_wait": 0.005})  # half the 10 ms period
    cfg = daq_config.build({"rt_priority": 0, "busy_wait": 0})
    assert cfg.realtime() == RealtimeRequest(0, -1, False, True)


@pytest.mark.slow
@needs_fifo
def test_daq_loop_in_a_thread_runs_fifo_and_keeps_its_ticks():
    cfg = loopback_config(rt_priority=30, control_rate=200.0)
    seen: dict = {}
    with server_thread(cfg) as server:
        link = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint))
        try:
            t_end = time.monotonic() + 2.0
            last = None
            while time.monotonic() < t_end:
                for r in link.poll(0.05):
                    link.send_heartbeat(r.frame)
                    link.send_command(np.zeros(12), r.frame)
                    last = r.frame
                if "rt" not in seen and server.rt.applied:
                    seen["rt"] = list(server.rt.applied)
        finally:
            link.close()
    assert server.stats.rt_refused == 0 and "SCHED_FIFO 30" in seen["rt"]
    assert last is not None and last.seq > 200  # 2 s at 200 Hz, after start-up
    assert int(last.counters[Counter.OVERRUNS]) < last.seq  # counted, not asserted to be 0: shared machine
    assert gc.isenabled()  # the loop gave the collector back when it ended


@pytest.mark.processes
@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0,
                    reason="needs setpriv and root to run the DAQ side without CAP_SYS_NICE")
def test_daq_server_refused_fifo_logs_it_and_runs(procs):
    cfg = loopback_config()
    p = procs.start(["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                     sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
                     "--set", f"state_endpoint={cfg.state_endpoint}",
                     "--set", f"command_endpoint={cfg.command_endpoint}", "--set", "rt_priority=80"], name="daq")
    link = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint))
    try:
        deadline = time.monotonic() + 30.0
        got = 0
        while got < 50 and time.monotonic() < deadline and p.poll() is None:
            for r in link.poll(0.05):
                link.send_heartbeat(r.frame)
                link.send_command(np.zeros(12), r.frame)
                got += 1
        assert got >= 50, f"no states from a DAQ side without real-time priority (exit {p.poll()})"
    finally:
        link.close()
    assert procs.stop(p) == 0  # libzmq would abort (exit -6) had the priority been forced on its threads
    out = procs.output(p)
    assert "real-time setting refused: SCHED_FIFO 80" in out
    assert "ZeroMQ I/O threads: real-time setting refused: SCHED_FIFO 80" in out
    assert "2 real-time settings refused" in out


@pytest.mark.processes
def test_frozen_gc_runs_the_modules_main_with_its_arguments_and_reports_the_pauses():
    # daq_server's main with a bad setting: exits 2 naming it, so the arguments went through.
    r = subprocess.run([sys.executable, "-m", "quad_hw_bridge.frozen_gc", "quad_hw_bridge.daq_server_node", "--no-ros",
                        "--set", "control_rate=fast"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "control_rate" in r.stderr
    line = [x for x in r.stderr.splitlines() if x.startswith("[frozen_gc]")]
    assert line and "quad_hw_bridge.daq_server_node" in line[0]
    assert int(line[0].split(": ")[1].split()[0]) > 1000  # objects frozen at start
    r = subprocess.run([sys.executable, "-m", "quad_hw_bridge.frozen_gc"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "usage" in r.stderr

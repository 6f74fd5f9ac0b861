"""Benchmark of the robot link (prints figures; not a test).

1. Link round trip at 500 Hz: daq_server(sim) in its own process; a client in this process
   answers each STATE frame at once with a HEARTBEAT and a COMMAND. The round trip is
   measured by the DAQ side on its own clock (STATE sent -> HEARTBEAT back) and reported in
   every STATE frame: median, p99, p99.9, max. Goal: p99 < 1 ms.
2. Full loop at the control rate: daq_server(sim) -> hw_bridge -> learner -> tension_controller
   -> hw_bridge -> daq_server, all real processes over DDS and ZeroMQ. The DAQ side measures
   encoder read -> voltage applied for each command (loop latency), and counts ticks whose
   command had not arrived by the next tick (missed deadlines). Without a learner node
   (g2p_learner.learner_node) an in-script stand-in answers each joint state with one
   Activation of the same stamp, as the learner does; the output says which ran.

    python bench/bench_link.py [--seconds 20] [--loop-seconds 30] [--control-rate 100]
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import free_tcp_endpoint
from quad_hw_bridge.protocol import U32_UNKNOWN, Counter
from quad_hw_bridge.realtime import RealtimeRequest, apply_realtime, fifo_argv, realtime_context, release_realtime


def _daq(state: str, command: str, rate: float, settings: list[str] = ()) -> subprocess.Popen:
    extra = [a for s in settings for a in ("--set", s)]
    return subprocess.Popen(
        [sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim", "--log-level",
         "warning", "--set", f"state_endpoint={state}", "--set", f"command_endpoint={command}",
         "--set", f"control_rate={rate}", *extra], start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)


def _pct(x: list[int]) -> str:
    a = np.asarray(x, dtype=np.float64) / 1e3
    return (f"median {np.median(a):7.0f} us  p99 {np.percentile(a, 99):7.0f} us  "
            f"p99.9 {np.percentile(a, 99.9):7.0f} us  max {a.max():7.0f} us  (n={a.size})")


def bench_round_trip(seconds: float, rate: float, daq_settings: list[str], client_rt: int) -> None:
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    daq = _daq(state, command, rate, daq_settings)
    # The client stands for hw_bridge's link thread: the same real-time settings.
    sys.setswitchinterval(0.0005)
    rt = apply_realtime(RealtimeRequest(client_rt, gc_freeze=client_rt > 0), "bench client")
    print(f"[link] client {rt.summary()}; DAQ settings {' '.join(daq_settings) or 'from its defaults'}")
    ctx, _ = realtime_context(client_rt, "bench client")
    link = DaqLink(LinkConfig(state, command), ctx=ctx)
    rtts: list[int] = []
    last_seq = None
    try:
        t_end = None
        v = np.zeros(12)
        n = 0
        while t_end is None or time.monotonic() < t_end:
            n += 1
            if rt.gc_frozen and n % 50 == 0:
                rt.collect()
            for r in link.poll(0.1):
                link.send_heartbeat(r.frame)
                link.send_command(v, r.frame)
                if t_end is None:
                    t_end = time.monotonic() + seconds + 1.0
                    first = r.frame
                if r.frame.link_rtt_ns != U32_UNKNOWN and r.frame.ack_cmd_seq and time.monotonic() > t_end - seconds:
                    rtts.append(r.frame.link_rtt_ns)
                last_seq = r.frame
            if daq.poll() is not None:
                raise RuntimeError("daq_server exited")
    finally:
        link.close()
        ctx.term()
        _stop(daq)
        release_realtime(rt)
    f = last_seq
    ticks = f.seq - first.seq + 1
    print(f"[link] {rate:g} Hz, {seconds:g} s: round trip {_pct(rtts)}")
    print(f"[link] states lost {link.stats.lost}/{ticks}, DAQ overruns {int(f.counters[Counter.OVERRUNS])}, "
          f"missed deadlines {int(f.counters[Counter.MISSED_DEADLINES])}, "
          f"p99 < 1 ms: {'yes' if np.percentile(rtts, 99) < 1e6 else 'NO'}")


def _stand_in_learner(stop: threading.Event) -> None:
    """Answers each /quad/joint_states with one Activation of the same stamp (mode IDLE, 0.1)."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from g2p_common import qos
    from g2p_msgs.msg import Activation

    rclpy.init()
    node = Node("learner_stand_in")
    pub = node.create_publisher(Activation, "/quad/activation", qos.CONTROL)

    def on(msg: JointState) -> None:
        a = Activation()
        a.header.stamp = msg.header.stamp
        a.activation = [0.1] * 12
        a.mode = Activation.IDLE
        pub.publish(a)

    node.create_subscription(JointState, "/quad/joint_states", on, qos.CONTROL)
    while not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()


def bench_full_loop(seconds: float, rate: float, node_rt: dict[str, int], node_nice: dict[str, int],
                    gc_mode: str) -> None:
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", str(40 + os.getpid() % 40))}
    os.environ.update(env)
    procs = [_daq(state, command, rate)]
    ros = ["--ros-args", "-p", "use_sim_time:=false"]
    def rt(name: str, argv: list[str]) -> list[str]:
        out, why = fifo_argv(node_rt.get(name, 0), argv)
        policy = f"SCHED_FIFO {node_rt[name]}" if out[0] == "chrt" else f"normal policy{f' ({why})' if why else ''}"
        if node_nice.get(name):
            out = ["nice", "-n", str(node_nice[name]), *out]
            policy += f", nice {node_nice[name]}"
        if gc_mode != "plain" and name != "hw_bridge":
            i = out.index(sys.executable) + 1
            out[i:i + 2] = ["-m", "quad_hw_bridge.frozen_gc", *(["--measure-only"] if gc_mode == "measure" else []),
                            out[i + 1]]
            policy += f", gc {gc_mode}"
        print(f"[loop] {name}: {policy}")
        return out

    procs.append(subprocess.Popen(rt("hw_bridge", [sys.executable, "-m", "quad_hw_bridge.hw_bridge_node", "--ros-args",
                                   "-p", f"state_endpoint:={state}", "-p", f"command_endpoint:={command}",
                                   "-p", f"control_rate:={rate}"]), env=env, start_new_session=True))
    procs.append(subprocess.Popen(rt("tension_controller",
                                     [sys.executable, "-m", "quad_hw_bridge.tension_controller_node", *ros]),
                                  env=env, start_new_session=True))
    stop = threading.Event()
    has_learner = importlib.util.find_spec("g2p_learner.learner_node") is not None
    if has_learner:
        procs.append(subprocess.Popen(rt("learner", [sys.executable, "-m", "g2p_learner.learner_node", *ros]), env=env,
                                      start_new_session=True))
        who = "learner node"
    else:
        threading.Thread(target=_stand_in_learner, args=(stop,), daemon=True).start()
        who = "stand-in learner (g2p_learner.learner_node not found)"
    observer = DaqLink(LinkConfig(state, command))
    lat: list[int] = []
    first = last = None
    try:
        t_start = time.monotonic()
        while True:
            for r in observer.poll(0.1):
                f = r.frame
                if first is None and f.counters[Counter.CMD_APPLIED] > rate:  # warmed up for 1 s
                    first, t_start = f, time.monotonic()
                if first is not None:
                    last = f
                    if f.loop_latency_ns != U32_UNKNOWN:
                        lat.append(f.loop_latency_ns)
            if first is not None and time.monotonic() - t_start > seconds:
                break
            if time.monotonic() - t_start > seconds + 60:
                raise RuntimeError("the loop never closed: no commands reached the DAQ side")
    finally:
        observer.close()
        stop.set()
        for p in reversed(procs):
            _stop(p)
    ticks = last.seq - first.seq
    missed = int(last.counters[Counter.MISSED_DEADLINES] - first.counters[Counter.MISSED_DEADLINES])
    applied = int(last.counters[Counter.CMD_APPLIED] - first.counters[Counter.CMD_APPLIED])
    print(f"[loop] {rate:g} Hz, {seconds:g} s through hw_bridge, {who}, tension_controller:")
    print(f"[loop] encoder read -> voltage out {_pct(lat)}")
    print(f"[loop] ticks {ticks}, commands applied {applied}, missed deadlines {missed} "
          f"({100.0 * missed / max(1, ticks):.2f} %), watchdog trips "
          f"{int(last.counters[Counter.WATCHDOG_TRIPS] - first.counters[Counter.WATCHDOG_TRIPS])}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="round-trip measurement length (s)")
    p.add_argument("--rate", type=float, default=500.0, help="round-trip test rate (Hz)")
    p.add_argument("--loop-seconds", type=float, default=30.0, help="full-loop measurement length (s)")
    p.add_argument("--control-rate", type=float, default=100.0)
    p.add_argument("--skip-loop", action="store_true")
    p.add_argument("--daq", action="append", default=[], metavar="NAME=VALUE",
                   help="daq_server setting for the round-trip test, e.g. rt_priority=0 busy_wait=0 gc_freeze=false")
    p.add_argument("--client-rt-priority", type=int, default=70,
                   help="SCHED_FIFO priority of this script's client thread, as hw_bridge's link thread; 0 = off")
    p.add_argument("--node-rt", action="append", default=[], metavar="NODE=PRIO",
                   help="start hw_bridge, tension_controller or learner under chrt -f PRIO (all its threads)")
    p.add_argument("--node-nice", action="append", default=[], metavar="NODE=NICE",
                   help="start hw_bridge, tension_controller or learner under nice -n NICE (e.g. -10)")
    p.add_argument("--gc", choices=("plain", "measure", "freeze"), default="freeze",
                   help="learner and tension_controller through quad_hw_bridge.frozen_gc: start-up objects frozen "
                        "(freeze), only gc pauses counted (measure), or run directly (plain)")
    args = p.parse_args()
    bench_round_trip(args.seconds, args.rate, args.daq, args.client_rt_priority)
    if not args.skip_loop:
        def pairs(items: list[str]) -> dict[str, int]:
            return {name: int(v) for name, _, v in (item.partition("=") for item in items)}

        bench_full_loop(args.loop_seconds, args.control_rate, pairs(args.node_rt), pairs(args.node_nice), args.gc)


if __name__ == "__main__":
    main()

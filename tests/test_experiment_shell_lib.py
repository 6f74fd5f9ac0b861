"""scripts/lib/common.sh with real processes: process groups, stop order, the reaper, domain locks;
scripts/lib/experiment.sh's learner jobs through the commander against a learner stand-in."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, wait_for

LIB = REPO / "scripts" / "lib" / "common.sh"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purpose.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _bash(script: str, tmp_path: Path, **kw) -> subprocess.Popen:
    # The default lock folder: domains taken here are then never used by a real run at once.
    env = {**{k: v for k, v in os.environ.items() if k != "G2P_LOCK_DIR"}, "G2P_STOP_TIMEOUT_S": "3"}
    return subprocess.Popen(["bash", "-c", f"set -euo pipefail; source {LIB}; {script}"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def _pids(path: Path) -> list[int]:
    return [int(p) for p in path.read_text().split()] if path.exists() else []


@pytest.mark.slow
def test_stop_all_stops_children_too_newest_first(tmp_path):
    # Each started command runs a child (as `ros2 run` may) and logs when it is stopped.
    order = tmp_path / "order"
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    g2p_setup_traps {tmp_path}
    for n in first second third; do
      g2p_start $n bash -c "trap 'echo $n >>{order}; exit 0' INT; sleep 300 & echo \\$! >{tmp_path}/child-$n; wait"
    done
    sleep 1
    echo "${{G2P_PGIDS[*]}}" >{tmp_path}/groups
    g2p_stop_all
    echo stopped
    """
    proc = _bash(script, tmp_path)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "stopped" in out
    assert order.read_text().split() == ["third", "second", "first"]
    for n in ("first", "second", "third"):
        child = int((tmp_path / f"child-{n}").read_text())
        wait_for(lambda c=child: not _alive(c), 10, f"child of {n} to end")
    for g in _pids(tmp_path / "groups"):
        assert not _alive(g)


@pytest.mark.slow
def test_a_stop_right_after_the_start_does_not_wait_forever(tmp_path):
    """A Ctrl-C right after g2p_start can find the new process before it has made its own
    process group (setsid): its group does not exist yet. Such a process (here one that never
    makes its own group, registered as g2p_start registers it) is still stopped, and g2p_stop
    returns instead of waiting for it."""
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    sleep 300 &
    G2P_NAMES+=(early); G2P_PGIDS+=($!)
    echo $! >{tmp_path}/pid
    g2p_stop early
    echo stopped
    """
    proc = _bash(script, tmp_path)
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the script and its sleep, should they still run
        except ProcessLookupError:
            pass
        proc.wait(5)
    assert proc.returncode == 0, err
    assert "stopped" in out
    assert not _alive(int((tmp_path / "pid").read_text()))


def test_the_reaper_stops_the_nodes_of_a_killed_script(tmp_path):
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    g2p_setup_traps {tmp_path}
    g2p_start sleeper sleep 300
    g2p_start other bash -c 'sleep 300; true'
    echo ready
    sleep 300
    """
    proc = _bash(script, tmp_path)
    assert proc.stdout.readline().strip() == "ready"
    groups = _pids(tmp_path / ".pgids")
    assert len(groups) == 2 and all(_alive(g) for g in groups)
    os.killpg(proc.pid, signal.SIGKILL)  # the script and its own group, not the nodes' groups
    proc.wait(10)
    wait_for(lambda: not any(_alive(g) for g in groups), 20, "the reaper to stop the orphaned groups")


@pytest.mark.slow
def test_sigint_stops_everything_and_exits_130(tmp_path):
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    g2p_setup_traps {tmp_path}
    g2p_start sleeper sleep 300
    echo ready
    while :; do sleep 0.2; done
    """
    proc = _bash(script, tmp_path)
    assert proc.stdout.readline().strip() == "ready"
    groups = _pids(tmp_path / ".pgids")
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C at a terminal does to the foreground group
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "caught SIGINT" in err
    assert not any(_alive(g) for g in groups)


def test_a_dead_node_is_named_with_its_log(tmp_path):
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    g2p_setup_traps {tmp_path}
    g2p_start crasher bash -c 'echo "bad parameter xyz" >&2; exit 2'
    g2p_start sleeper sleep 300
    sleep 1
    g2p_call 30 {tmp_path}/call.log sleep 20
    """
    proc = _bash(script, tmp_path)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "crasher stopped unexpectedly (exit status 2)" in err and "bad parameter xyz" in err
    assert not any(_alive(g) for g in _pids(tmp_path / ".pgids"))


@pytest.mark.slow
def test_a_hung_call_times_out_loudly(tmp_path):
    script = f"""
    G2P_LOG_DIR={tmp_path}/logs
    g2p_setup_traps {tmp_path}
    g2p_call 2 {tmp_path}/call.log sleep 60
    """
    t0 = time.monotonic()
    proc = _bash(script, tmp_path)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "did not finish within 2 s" in err
    assert time.monotonic() - t0 < 30


def test_domains_are_locked_per_run(tmp_path):
    hold = "g2p_pick_domain; echo $ROS_DOMAIN_ID; sleep 30"
    a = _bash(hold, tmp_path)
    b = _bash(hold, tmp_path)
    da, db = int(a.stdout.readline()), int(b.stdout.readline())
    assert da != db
    assert not 20 <= da <= 99 and not 20 <= db <= 99  # the test suite's own range
    forced = _bash(f"G2P_DOMAIN_ID={da}; g2p_pick_domain", tmp_path)
    _, err = forced.communicate(timeout=30)
    assert forced.returncode == 1 and f"ROS domain {da} is in use" in err
    for p in (a, b):
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
    again = _bash(f"G2P_DOMAIN_ID={da}; g2p_pick_domain; echo $ROS_DOMAIN_ID", tmp_path)
    out, err = again.communicate(timeout=30)
    assert again.returncode == 0 and int(out) == da, err


def test_results_folders_are_never_reused(tmp_path):
    proc = _bash(f"g2p_new_results_dir {tmp_path}/r; g2p_new_results_dir {tmp_path}/r", tmp_path)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out.split() == [f"{tmp_path}/r", f"{tmp_path}/r-2"]


@pytest.mark.ros
def test_learner_jobs_go_through_the_commander_and_fail_with_the_nodes_reason(tmp_path, procs):
    # The learner's job endpoints without a robot (tests/ros2cli_action_node.py).
    procs.start([sys.executable, str(REPO / "tests" / "ros2cli_action_node.py"), "--ros-args", "-p", "speed:=10.0"],
                name="learner")
    script = f"""
    source {REPO / "scripts" / "lib" / "experiment.sh"}
    G2P_LOG_DIR={tmp_path}/logs; mkdir -p "$G2P_LOG_DIR"
    G2P_TIMEOUT_FACTOR=4; G2P_BABBLE_S=2; G2P_TRIAL_S=0.5; G2P_SEED=3
    if (g2p_exp_refine 1); then echo "refine before babbling passed"; exit 9; fi
    g2p_exp_babble
    g2p_exp_refine 2
    echo ok
    """
    proc = _bash(script, tmp_path)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and out.strip() == "ok", out + err
    assert "ERROR: /g2p/refinement rejected the goal: no inverse maps yet: babble first" in err
    assert "babbling done: 200 pairs; seed 3;" in err
    assert (tmp_path / "logs" / "call-refine.log").read_text().strip().endswith("2 trials")

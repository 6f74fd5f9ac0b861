"""Fallback ros2: command table, unsupported commands, `ros2 run`, hz statistics, delegation.

No DDS traffic here (the graph commands are in test_ros2cli_graph.py).
"""
from __future__ import annotations

import importlib.util
import os
import sys
import textwrap

import pytest
from ros2cli_support import fallback_cmd, fallback_env, make_prefix, ros2

from g2p_common import ros2cli
from g2p_common.ros2cli import COMMANDS, Command, find_real_ros2, load_command
from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.rates import NS_PER_S, RateMeter
from g2p_common.ros2cli.run_cmd import find_executable

# --- the command table ---------------------------------------------------------------------


def test_help_lists_every_command():
    result = ros2("--help")
    assert result.returncode == 0
    for name, cmd in COMMANDS.items():
        assert f"  {name}" in result.stdout
        for verb in cmd.verbs:
            assert verb in result.stdout
    assert ros2().stdout == result.stdout  # no arguments: the same help, status 0


def test_unknown_command_exits_non_zero_and_names_what_is_supported():
    result = ros2("launch", "pkg", "file.launch.py")
    assert result.returncode == 2
    assert "'launch' is not a command of this fallback ros2" in result.stderr
    assert "topic {echo,hz,list,pub}" in result.stderr and "service {call,list}" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(("args", "verbs"), [
    (["topic", "info", "/x"], "ros2 topic echo, ros2 topic hz, ros2 topic list, ros2 topic pub"),
    (["service", "type", "/x"], "ros2 service call, ros2 service list"),
    (["param", "list"], "ros2 param get, ros2 param set"),
    (["node", "info", "/n"], "ros2 node list"),
    (["node"], "ros2 node list"),
])
def test_unknown_verb_exits_non_zero_and_names_the_verbs(args, verbs):
    result = ros2(*args)
    assert result.returncode == 2
    assert "by this fallback ros2. Supported: " + verbs in result.stderr


def test_verb_usage_errors_are_argparse_style():
    result = ros2("topic", "pub", "/only_topic")
    assert result.returncode == 2
    assert "the following arguments are required: message_type" in result.stderr
    result = ros2("service", "call", "/x", "std_srvs/srv/Trigger", "--bogus")
    assert result.returncode == 2 and "unrecognized arguments: --bogus" in result.stderr


def test_bag_is_a_lazy_import_of_the_recording_module():
    assert COMMANDS["bag"].target == "g2p_learner.bag_cli:main"
    result = ros2("bag", "info", "nothing")
    if importlib.util.find_spec("g2p_learner.bag_cli") is None:
        assert result.returncode == 1
        assert "ros2 bag: not available: module g2p_learner.bag_cli is not installed" in result.stderr
        assert "Traceback" not in result.stderr
    else:
        # The recording work has landed: the command line reaches its main(argv), which
        # refuses the missing bag its own way.
        assert result.returncode != 0
        assert "is not installed" not in result.stderr and "Traceback" not in result.stderr
    # The other commands do not depend on it.
    assert ros2("topic", "--help").returncode == 0


def test_load_command_reports_missing_module_function_and_import_errors(tmp_path, monkeypatch):
    with pytest.raises(CliError, match=r"ros2 x: not available: module no_such_mod\.cli is not installed "
                                       r"\(it comes with the future work\)"):
        load_command(Command("x", "no_such_mod.cli:main", "x", provided_by="the future work"))
    (tmp_path / "cli_broken_mod.py").write_text("import no_such_dependency_here\n")
    (tmp_path / "cli_nomain_mod.py").write_text("VALUE = 1\n")
    (tmp_path / "cli_good_mod.py").write_text("def main(argv):\n    print('got', argv)\n    return 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(CliError, match="importing cli_broken_mod failed: No module named 'no_such_dependency_here'"):
        load_command(Command("y", "cli_broken_mod:main", "y"))
    with pytest.raises(CliError, match=r"cli_nomain_mod has no function main\(argv\) -> int"):
        load_command(Command("z", "cli_nomain_mod:main", "z"))
    monkeypatch.setitem(COMMANDS, "good", Command("good", "cli_good_mod:main", "a test command", verbs=("go",)))
    assert ros2cli.main(["good", "go", "--flag"]) == 3
    assert ros2cli.main(["good", "stop"]) == 2


# --- ros2 run ------------------------------------------------------------------------------

SHOW = textwrap.dedent(f"""\
    #!{sys.executable}
    import os, sys
    print("pid", os.getpid())
    print("argv", sys.argv[1:])
    sys.exit(int(os.environ.get("EXIT_WITH", "0")))
    """)


def test_run_finds_executables_through_the_ament_index(tmp_path):
    prefix = make_prefix(tmp_path / "p1", "demo_pkg", {"tool": SHOW, "sub/nested": SHOW, ".hidden/tool2": SHOW})
    (prefix / "lib" / "demo_pkg" / "data.txt").write_text("not executable")
    other = make_prefix(tmp_path / "p2", "other_pkg", {"tool": SHOW})
    paths = os.pathsep.join([str(other), str(prefix)])
    assert find_executable("demo_pkg", "tool", paths) == str(prefix / "lib" / "demo_pkg" / "tool")
    assert find_executable("demo_pkg", "nested", paths) == str(prefix / "lib" / "demo_pkg" / "sub" / "nested")
    with pytest.raises(CliError, match=r"No executable found; demo_pkg has: nested, tool"):
        find_executable("demo_pkg", "tool2", paths)  # in a dot folder
    with pytest.raises(CliError, match="No executable found"):
        find_executable("demo_pkg", "data.txt", paths)
    with pytest.raises(CliError, match="Package 'missing_pkg' not found"):
        find_executable("missing_pkg", "tool", paths)
    make_prefix(tmp_path / "p1", "demo_pkg", {"again/tool": SHOW})
    with pytest.raises(CliError, match=r"Multiple executables found:\n- .*tool\n- .*tool"):
        find_executable("demo_pkg", "tool", paths)


def test_run_execs_the_executable_with_ros_args_and_its_exit_status(tmp_path):
    import subprocess

    prefix = make_prefix(tmp_path, "demo_pkg", {"tool": SHOW})
    env = fallback_env({"AMENT_PREFIX_PATH": str(prefix), "EXIT_WITH": "3"})
    proc = subprocess.Popen(
        fallback_cmd("run", "demo_pkg", "tool", "a b", "--ros-args", "-p", "x:=1", "-r", "__node:=n"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    # exec, not a child: the process ros2 run started is the executable itself.
    assert f"pid {proc.pid}\n" in out
    assert "argv ['a b', '--ros-args', '-p', 'x:=1', '-r', '__node:=n']" in out


def test_run_errors(tmp_path):
    make_prefix(tmp_path, "demo_pkg", {"tool": SHOW})
    env = {"AMENT_PREFIX_PATH": str(tmp_path)}
    result = ros2("run", "demo_pkg", "nope", env=env)
    assert result.returncode == 1 and "No executable found; demo_pkg has: tool" in result.stderr
    result = ros2("run", "nopkg", "tool", env=env)
    assert result.returncode == 1 and "Package 'nopkg' not found" in result.stderr
    result = ros2("run", "demo_pkg", env=env)
    assert result.returncode == 2 and "required: executable_name" in result.stderr
    result = ros2("run", "--prefix", "env SHOWN=1", "demo_pkg", "tool", env=env)
    assert result.returncode == 0 and "argv []" in result.stdout


def test_run_real_workspace_executables_are_found():
    # The workspace's own packages, as scripts/env.sh registers them.
    path = find_executable("trajectory_gen", "trajectory_generator")
    assert path.endswith(os.path.join("lib", "trajectory_gen", "trajectory_generator"))


# --- hz statistics -------------------------------------------------------------------------


def test_rate_meter_reports_once_per_second_of_its_clock():
    meter = RateMeter()
    reports = []
    for k in range(1, 45):  # 20 Hz for 2.2 s
        meter.add(k * 50_000_000)
        r = meter.report()
        if r is not None:
            reports.append(r)
    # The first arrival with an interval (t = 0.1 s) starts the period: reports at 1.1 s and 2.1 s.
    assert [r.window for r in reports] == [21, 41]
    r = reports[0]
    assert r.rate_hz == pytest.approx(20.0) and r.min_s == pytest.approx(0.05) and r.std_dev_s == pytest.approx(0)
    assert r.format() == "average rate: 20.000\n\tmin: 0.050s max: 0.050s std dev: 0.00000s window: " + str(r.window)


def test_rate_meter_window_jitter_and_time_reset():
    meter = RateMeter(window_size=4)
    t = 0
    for dt in (100, 300, 100, 300, 100, 300):
        t += dt * 1_000_000
        meter.add(t)
    meter.report()
    meter.add(t + 2 * NS_PER_S)  # a 2 s gap enters the window
    r = meter.report()
    assert r is not None and r.window == 4 and r.max_s == pytest.approx(2.0)
    assert meter.add(5) is True  # the clock went back (e.g. a simulation restarted): reset
    assert meter.report() is None
    with pytest.raises(ValueError):
        RateMeter(window_size=0)


# --- staying out of the way of a real ros2cli ----------------------------------------------


def test_a_real_ros2_on_path_is_found_and_the_fallback_wrapper_is_not(tmp_path):
    ours = tmp_path / "venv_bin"
    ours.mkdir()
    (ours / "ros2").write_text('#!/bin/sh\nexec python -m g2p_common.ros2cli "$@"\n')
    (ours / "ros2").chmod(0o755)
    assert find_real_ros2(str(ours)) is None
    real = tmp_path / "opt_ros_bin"
    real.mkdir()
    (real / "ros2").write_text('#!/bin/sh\necho "real ros2 got: $*"\n')
    (real / "ros2").chmod(0o755)
    path = os.pathsep.join([str(ours), str(real)])
    assert find_real_ros2(path) == str(real / "ros2")
    import subprocess

    env = {**os.environ, "PATH": path + os.pathsep + os.environ["PATH"]}
    env.pop("G2P_ROS2_FALLBACK", None)
    out = subprocess.run(fallback_cmd("topic", "list", "-t"), capture_output=True, text=True, env=env, timeout=60)
    assert out.stdout == "real ros2 got: topic list -t\n"
    env["G2P_ROS2_FALLBACK"] = "1"
    out = subprocess.run(fallback_cmd("--help"), capture_output=True, text=True, env=env, timeout=60)
    assert "fallback" in out.stdout


def test_setup_writes_a_wrapper_that_runs_the_fallback():
    from conftest import REPO

    wrapper = REPO / ".venv" / "bin" / "ros2"
    if not wrapper.exists():
        pytest.skip("system ROS mode: the real ros2 is used, no fallback wrapper")
    assert b"g2p_common.ros2cli" in wrapper.read_bytes()
    result = __import__("subprocess").run([str(wrapper), "--help"], capture_output=True, text=True, timeout=60,
                                          env=fallback_env())
    assert result.returncode == 0 and "fallback" in result.stdout


@pytest.mark.ros
@pytest.mark.parametrize(("args", "expected"), [
    (["service", "call", "x y", "std_srvs/srv/Trigger"], "ros2 service: Invalid service name"),
    (["topic", "pub", "--once", "1abc", "std_msgs/msg/String"], "ros2 topic: Invalid topic name"),
    (["topic", "pub", "--once", "-n", "a b", "/x", "std_msgs/msg/String"], "ros2 topic: Invalid node name"),
    (["topic", "echo", "/a b", "std_msgs/msg/String", "--once"], "ros2 topic: topic name '/a b' is invalid"),
    (["service", "call", "/x", "std_srvs/srv/Trigger", "-r", "0"], "rate must be greater than zero"),
])
def test_bad_names_and_values_are_errors_not_tracebacks(ros_domain, args, expected):
    result = ros2(*args)
    assert result.returncode == 1
    assert expected in result.stderr and "Traceback" not in result.stderr

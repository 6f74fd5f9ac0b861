"""A small fallback ``ros2`` command for machines without ros2cli (ROS 2 from PyPI wheels).

``scripts/setup.sh`` writes ``.venv/bin/ros2``, which runs ``python -m g2p_common.ros2cli``. It
supports, with the arguments and the output formats of the Jazzy ros2cli, the part of the
command line the project's scripts and users need:

    ros2 run PKG EXE [args...] [--ros-args ...]
    ros2 topic list [-t] | echo TOPIC [TYPE] [--once] | pub [--once | -r RATE] TOPIC TYPE [YAML]
               | hz TOPIC
    ros2 service list [-t] | call SERVICE TYPE [YAML] [-r RATE]
    ros2 node list
    ros2 param get NODE NAME | set NODE NAME VALUE
    ros2 action list [-t] | info ACTION [-t] | send_goal ACTION TYPE [GOAL] [-f]
    ros2 bag ...          (provided by g2p_learner.bag_cli, the recording work)

Anything else exits with status 2 and names what is supported. Each invocation is
self-contained: one short-lived hidden node on its own context, no daemon left behind.
Where a real ros2cli is installed (a ``ros2`` elsewhere on PATH), the fallback hands the whole
command line to it and stays out of the way; ``G2P_ROS2_FALLBACK=1`` forces the fallback.

Adding a command
----------------
Every command lives in the one table :data:`COMMANDS` below. To add one:

1. write a module with ``main(argv: list[str]) -> int``; ``argv`` is the command line after the
   command word (``ros2 bag record -o out /t`` gives ``["record", "-o", "out", "/t"]``) and the
   return value is the exit status. Raise :class:`g2p_common.ros2cli.errors.CliError` (or
   return a non-zero status after printing to stderr) for user errors; never let a traceback
   out for bad input;
2. add a :class:`Command` row: its name, ``"package.module:function"`` (imported only when the
   command is used, so a missing optional module breaks only that command), a one-line summary,
   the verbs it supports (checked here, so a wrong verb gets the supported list), and, for a
   module that lives in another package, ``provided_by`` naming where it comes from (shown if
   the module is not installed yet);
3. add a test under ``tests/test_ros2cli_*.py`` and run ``scripts/setup.sh`` if you added files
   to g2p_common (it is installed by CMake).

The ``bag`` row is an example of 2.: ``g2p_learner.bag_cli`` does not have to exist for the other
commands to work; ``ros2 bag`` then says what is missing.
"""
from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from g2p_common.ros2cli.errors import CliError

# Exit statuses, as the real ros2cli uses them: 1 for a failed command, 2 for a usage error.
EXIT_FAILURE = 1
EXIT_USAGE = 2

FORCE_FALLBACK_ENV = "G2P_ROS2_FALLBACK"
DEBUG_ENV = "G2P_ROS2_DEBUG"
# Text that marks the fallback's own wrapper script (written by scripts/setup.sh).
FALLBACK_MARKER = b"g2p_common.ros2cli"


@dataclass(frozen=True)
class Command:
    """One ``ros2 <command>``: where its ``main(argv) -> int`` lives and what it supports."""

    name: str
    target: str
    summary: str
    verbs: tuple[str, ...] = ()
    provided_by: str = ""


COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command("action", "g2p_common.ros2cli.action_cmd:main", "Various action related sub-commands",
                verbs=("info", "list", "send_goal")),
        Command("bag", "g2p_learner.bag_cli:main", "Various rosbag related sub-commands",
                verbs=("info", "play", "record", "reindex"),
                provided_by="the MCAP recording work in g2p_learner"),
        Command("node", "g2p_common.ros2cli.node_cmd:main", "Various node related sub-commands",
                verbs=("list",)),
        Command("param", "g2p_common.ros2cli.param_cmd:main", "Various param related sub-commands",
                verbs=("get", "set")),
        Command("run", "g2p_common.ros2cli.run_cmd:main", "Run a package specific executable"),
        Command("service", "g2p_common.ros2cli.service_cmd:main",
                "Various service related sub-commands", verbs=("call", "list")),
        Command("topic", "g2p_common.ros2cli.topic_cmd:main", "Various topic related sub-commands",
                verbs=("echo", "hz", "list", "pub")),
    )
}


def usage() -> str:
    """The top-level help text: every command and its verbs."""
    width = max(len(name) for name in COMMANDS)
    lines = [
        "usage: ros2 [-h] <command> ...",
        "",
        "ros2 is an extensible command-line tool for ROS 2.",
        "This is the G2P workspace's fallback (no ros2cli is installed here); it supports:",
        "",
        "Commands:",
    ]
    for name in sorted(COMMANDS):
        cmd = COMMANDS[name]
        verbs = f" ({', '.join(cmd.verbs)})" if cmd.verbs else ""
        lines.append(f"  {name.ljust(width)}  {cmd.summary}{verbs}")
    lines += ["", "  Call `ros2 <command> -h` for more detailed usage."]
    return "\n".join(lines)


def _supported_summary() -> str:
    parts = []
    for name in sorted(COMMANDS):
        verbs = COMMANDS[name].verbs
        parts.append(f"{name} {{{','.join(verbs)}}}" if verbs else name)
    return ", ".join(parts)


def load_command(cmd: Command) -> Callable[[list[str]], int]:
    """Import a command's ``main``; a missing module becomes a :class:`CliError` saying so.

    Raises:
        CliError: if the module is not installed, fails to import, or has no such function.
    """
    module_name, _, func_name = cmd.target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if module_name == missing or module_name.startswith(missing + "."):
            where = f" (it comes with {cmd.provided_by})" if cmd.provided_by else ""
            raise CliError(
                f"ros2 {cmd.name}: not available: module {module_name} is not installed{where}. "
                "Once it exists, run scripts/setup.sh and try again."
            ) from None
        raise CliError(f"ros2 {cmd.name}: importing {module_name} failed: {exc}") from None
    except ImportError as exc:
        raise CliError(f"ros2 {cmd.name}: importing {module_name} failed: {exc}") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise CliError(f"ros2 {cmd.name}: {module_name} has no function {func_name}(argv) -> int")
    return func


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``ros2`` command line (without the program name); return the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = args[0], args[1:]
    cmd = COMMANDS.get(name)
    if cmd is None:
        print(
            f"ros2: '{name}' is not a command of this fallback ros2 (ros2cli is not installed here). "
            f"Supported: {_supported_summary()}. Call `ros2 -h` for details.",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if cmd.verbs and (not rest or (rest[0] not in cmd.verbs and rest[0] not in ("-h", "--help"))):
        given = f"'{rest[0]}' is not supported" if rest else "a verb is required"
        print(
            f"ros2 {name}: {given} by this fallback ros2. Supported: "
            + ", ".join(f"ros2 {name} {v}" for v in cmd.verbs),
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        return int(load_command(cmd)(rest) or 0)
    except CliError as exc:
        print(str(exc), file=sys.stderr)
        return exc.status
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:
        # The reader went away (e.g. `ros2 topic echo ... | head`); nothing left to say.
        _silence_stdout()
        return 0
    except (ValueError, RuntimeError) as exc:
        # What rclpy raises for a bad name or a failed call; the real ros2cli prints these too.
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"ros2 {name}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:
        # rclpy's own refusals of user input (an invalid topic, service or node name, ...).
        if type(exc).__module__ != "rclpy.exceptions" or os.environ.get(DEBUG_ENV):
            raise
        print(f"ros2 {name}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass


def find_real_ros2(path_env: str | None = None) -> str | None:
    """A ``ros2`` on PATH that is not this fallback (a real ros2cli), or None."""
    for folder in (path_env if path_env is not None else os.environ.get("PATH", "")).split(os.pathsep):
        if not folder:
            continue
        candidate = os.path.join(folder, "ros2")
        if not (os.path.isfile(candidate) and os.access(candidate, os.X_OK)):
            continue
        try:
            with open(candidate, "rb") as fh:
                head = fh.read(4096)
        except OSError:
            continue
        if FALLBACK_MARKER not in head:
            return candidate
    return None

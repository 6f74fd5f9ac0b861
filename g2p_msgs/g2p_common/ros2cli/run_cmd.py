"""``ros2 run [--prefix CMD] PKG EXE [args...]``: start an executable found through the ament index.

Like ros2cli, the package's install prefix comes from the ament index (the
``share/ament_index/resource_index/packages/PKG`` marker in one of ``AMENT_PREFIX_PATH``'s
prefixes), and the executable is the file named EXE under ``<prefix>/lib/PKG`` (sub-folders
included, folders starting with a dot skipped) that is executable. Everything after EXE,
``--ros-args ...`` included, goes to it unchanged.

Unlike ros2cli, which starts the executable as a child and waits, the fallback replaces itself
with it (``exec``): the PID a script gets from ``ros2 run ... &`` is the node's own, so a signal
sent to it reaches the node, and nothing is left behind if the caller is killed.
"""
from __future__ import annotations

import os
import shlex
import sys

from g2p_common.ros2cli.errors import CliError

USAGE = "usage: ros2 run [-h] [--prefix PREFIX] package_name executable_name [argv ...]"
HELP = f"""{USAGE}

Run a package specific executable

positional arguments:
  package_name     Name of the ROS package
  executable_name  Name of the executable
  argv             Pass arbitrary arguments to the executable

options:
  -h, --help       show this help message and exit
  --prefix PREFIX  Prefix command, which should go before the executable. Command must be
                   wrapped in quotes if it contains spaces (e.g. --prefix 'gdb -ex run --args')."""


def package_prefix(package: str, ament_prefix_path: str | None = None) -> str:
    """The install prefix of ``package`` from the ament index.

    Raises:
        CliError: if no prefix of ``AMENT_PREFIX_PATH`` registers the package.
    """
    paths = ament_prefix_path if ament_prefix_path is not None else os.environ.get("AMENT_PREFIX_PATH", "")
    for prefix in paths.split(os.pathsep):
        if prefix and os.path.isfile(
            os.path.join(prefix, "share", "ament_index", "resource_index", "packages", package)
        ):
            return prefix
    hint = "" if paths else " (AMENT_PREFIX_PATH is empty: source scripts/env.sh first)"
    raise CliError(f"Package '{package}' not found{hint}")


def executable_paths(prefix: str, package: str) -> list[str]:
    """Every executable file under ``<prefix>/lib/<package>``, in a stable order."""
    found = []
    for folder, dirs, files in os.walk(os.path.join(prefix, "lib", package)):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            path = os.path.join(folder, name)
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def find_executable(package: str, executable: str, ament_prefix_path: str | None = None) -> str:
    """The path of ``executable`` of ``package``.

    Raises:
        CliError: if the package is unknown, or it has no such executable or several.
    """
    prefix = package_prefix(package, ament_prefix_path)
    candidates = executable_paths(prefix, package)
    matches = [p for p in candidates if os.path.basename(p) == executable]
    if len(matches) > 1:
        raise CliError("Multiple executables found:" + "".join(f"\n- {p}" for p in matches))
    if not matches:
        names = sorted({os.path.basename(p) for p in candidates})
        listing = f"; {package} has: {', '.join(names)}" if names else f"; {package} has no executables"
        raise CliError(f"No executable found{listing}")
    return matches[0]


def main(argv: list[str]) -> int:
    """Find the executable and exec it (returns only on error)."""
    args = list(argv)
    prefix_cmd: list[str] = []
    while args and args[0].startswith("-"):
        opt = args.pop(0)
        if opt in ("-h", "--help"):
            print(HELP)
            return 0
        if opt == "--prefix" and args:
            prefix_cmd = shlex.split(args.pop(0))
        elif opt.startswith("--prefix="):
            prefix_cmd = shlex.split(opt.split("=", 1)[1])
        else:
            print(f"{USAGE}\nros2 run: error: unrecognized option {opt}", file=sys.stderr)
            return 2
    if len(args) < 2:
        missing = "package_name, executable_name" if not args else "executable_name"
        print(f"{USAGE}\nros2 run: error: the following arguments are required: {missing}", file=sys.stderr)
        return 2
    package, executable, rest = args[0], args[1], args[2:]
    path = find_executable(package, executable)
    cmd = [*prefix_cmd, path, *rest]
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvp(cmd[0], cmd)
    except OSError as exc:
        raise CliError(f"ros2 run: could not start {cmd[0]}: {exc.strerror}") from None
    return 1  # not reached

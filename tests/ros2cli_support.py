"""Helpers for the fallback ros2 tests: run the command, and a throw-away ament package prefix."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import REPO

DEMO_PACKAGE = "g2p_cli_demo"
DEMO_EXECUTABLE = "cli_demo"
DEMO_NODE = REPO / "tests" / "ros2cli_demo_node.py"


def fallback_cmd(*args: str) -> list[str]:
    """The fallback ros2 command line (the fallback itself even where a real ros2cli exists)."""
    return [sys.executable, "-m", "g2p_common.ros2cli", *args]


def fallback_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    return {**os.environ, "G2P_ROS2_FALLBACK": "1", "PYTHONUNBUFFERED": "1", **(extra or {})}


def ros2(*args: str, timeout_s: float = 60.0, env: dict[str, str] | None = None,
         input_text: str | None = None) -> subprocess.CompletedProcess:
    """Run ``ros2 ARGS`` (the fallback) to completion; stdout and stderr as text."""
    return subprocess.run(fallback_cmd(*args), capture_output=True, text=True, timeout=timeout_s,
                          env=fallback_env(env), input=input_text, stdin=None if input_text else subprocess.DEVNULL)


def make_prefix(root: Path, package: str, executables: dict[str, str]) -> Path:
    """An install prefix registering ``package`` in the ament index, with executable scripts.

    ``executables`` maps a path under ``lib/<package>/`` to the script's text (made executable).
    """
    marker = root / "share" / "ament_index" / "resource_index" / "packages" / package
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    for rel, text in executables.items():
        path = root / "lib" / package / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        path.chmod(0o755)
    return root


def demo_prefix(root: Path) -> dict[str, str]:
    """A prefix with the demo node as ``ros2 run g2p_cli_demo cli_demo``; returns the env to use."""
    script = f'#!/bin/sh\nexec "{sys.executable}" "{DEMO_NODE}" "$@"\n'
    make_prefix(root, DEMO_PACKAGE, {DEMO_EXECUTABLE: script})
    return {"AMENT_PREFIX_PATH": f"{root}{os.pathsep}{os.environ.get('AMENT_PREFIX_PATH', '')}"}

"""Message types by name: their Python classes, ``ros2msg`` definitions and type hashes.

A bag names each topic's type as ``pkg/msg/Type``. To record or play it, the recorder and
the replay need the type's Python class (for rclpy's type support), the full message
definition that goes into the MCAP schema, and the type description hash that goes into
``metadata.yaml``. All three come from the installed interface packages:

- the class from ``import pkg.msg``;
- the definition from ``share/pkg/msg/Type.msg`` (found through the ament index, or, when
  ``AMENT_PREFIX_PATH`` is not set, next to the Python package: both the venv prefix of the
  PyPI wheels and colcon's ``install/<pkg>`` keep ``lib/python3.X/site-packages/pkg`` beside
  ``share/pkg``), followed by each type it depends on, recursively, sorted, each once, after a
  line of 80 ``=`` and a line ``MSG: pkg/Type`` (what rosbag2 writes and what the ``mcap``
  ROS 2 decoder and ``rosbags`` parse);
- the hash from ``share/pkg/msg/Type.json`` (written by rosidl next to the ``.msg``); the
  recorder prefers the hash a live publisher announces and uses this one as a fallback.

No rclpy import here.
"""
from __future__ import annotations

import functools
import importlib
import json
import re
from pathlib import Path
from typing import Any

from g2p_common.type_import import InterfaceImportError, import_interface

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
SEPARATOR = "=" * 80

_NAME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$")


class UnknownTypeError(LookupError):
    """A message type that this installation cannot provide (class, definition or hash)."""


def normalize_type(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` as ``pkg/msg/Type``.

    Raises:
        UnknownTypeError: if the name is not of that form (e.g. a service or action type).
    """
    m = _NAME_RE.match(type_name.strip())
    if not m:
        raise UnknownTypeError(
            f"{type_name!r} is not a message type name; expected pkg/msg/Type (e.g. sensor_msgs/msg/JointState)")
    return f"{m.group(1)}/msg/{m.group(2)}"


def _split(type_name: str) -> tuple[str, str]:
    pkg, _, name = normalize_type(type_name).split("/")
    return pkg, name


def import_message_type(type_name: str) -> Any:
    """The Python class of a message type, e.g. ``sensor_msgs/msg/JointState``.

    Raises:
        UnknownTypeError: if the package or the type is not installed here.
    """
    pkg, name = _split(type_name)
    try:
        cls = import_interface(pkg, "msg", name)
    except InterfaceImportError as exc:
        if exc.missing_package:
            raise UnknownTypeError(
                f"message type {type_name}: package {pkg!r} is not installed here (source the workspace that "
                f"builds it, e.g. `source scripts/env.sh`)") from None
        raise UnknownTypeError(f"message type {type_name}: package {pkg!r} has no message {name!r}") from None
    except ImportError as exc:
        raise UnknownTypeError(f"message type {type_name}: importing {pkg}.msg failed: {exc}") from None
    if not hasattr(cls, "_TYPE_SUPPORT"):
        raise UnknownTypeError(f"message type {type_name}: package {pkg!r} has no message {name!r}")
    return cls


@functools.cache
def package_share(pkg: str) -> Path:
    """The ``share/<pkg>`` folder of an installed interface package.

    Raises:
        UnknownTypeError: if neither the ament index nor the package's install prefix has it.
    """
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            return Path(get_package_share_directory(pkg))
        except (PackageNotFoundError, KeyError, ValueError):
            pass
    except ImportError:
        pass
    try:
        module = importlib.import_module(pkg)
    except ImportError:
        raise UnknownTypeError(f"package {pkg!r} is not installed here (source the workspace that builds it)") from None
    # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>/share/<pkg>
    for parent in Path(module.__file__).resolve().parents:
        candidate = parent / "share" / pkg
        if (candidate / "msg").is_dir():
            return candidate
    raise UnknownTypeError(f"package {pkg!r}: no share/{pkg}/msg folder found (set AMENT_PREFIX_PATH, e.g. by "
                           f"`source scripts/env.sh`)")


@functools.cache
def _msg_text(type_name: str) -> str:
    pkg, name = _split(type_name)
    path = package_share(pkg) / "msg" / f"{name}.msg"
    try:
        return path.read_text()
    except OSError:
        raise UnknownTypeError(f"message type {type_name}: no definition at {path}") from None


def field_types(pkg: str, text: str) -> list[str]:
    """The message types (``pkg/msg/Type``) that the fields of a ``.msg`` text use.

    Constants and primitive fields are skipped; ``Header`` means ``std_msgs/msg/Header``
    and a bare name a type of the same package, as in rosidl.
    """
    found: list[str] = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        token = line.split()[0]
        base = re.sub(r"\[.*\]$", "", token)       # float64[], Point[3], string[<=4]
        base = re.sub(r"<=\d+$", "", base)          # string<=10
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            found.append(normalize_type(base))
        elif base == "Header":
            found.append("std_msgs/msg/Header")
        else:
            found.append(f"{pkg}/msg/{base}")
    return found


@functools.cache
def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of a type: its text, then every dependency's.

    Raises:
        UnknownTypeError: if the type or one of its dependencies has no ``.msg`` file here.
    """
    root = normalize_type(type_name)
    deps: set[str] = set()
    todo = [root]
    while todo:
        current = todo.pop()
        pkg = current.split("/")[0]
        for dep in field_types(pkg, _msg_text(current)):
            if dep not in deps and dep != root:
                deps.add(dep)
                todo.append(dep)
    parts = [_msg_text(root).rstrip("\n")]
    for dep in sorted(deps):
        pkg, name = _split(dep)
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{_msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@functools.cache
def type_description_hash(type_name: str) -> str:
    """The RIHS01 type description hash rosidl computed for a type, or "" if not found."""
    pkg, name = _split(type_name)
    try:
        path = package_share(pkg) / "msg" / f"{name}.json"
        data = json.loads(path.read_text())
    except (UnknownTypeError, OSError, ValueError):
        return ""
    full = normalize_type(type_name)
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""

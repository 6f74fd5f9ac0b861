"""Find message and service classes from their names, as ros2cli does.

Accepted names: ``pkg/msg/Type``, ``pkg/srv/Type`` and ``pkg/action/Type`` (full form) and the
short ``pkg/Type``, where the kind (``msg``, ``srv`` or ``action``) is implied by the command.
No rclpy import: the generated Python modules of the interface packages are imported directly.
"""
from __future__ import annotations

import importlib
from typing import Any

from g2p_common.ros2cli.errors import CliError
from g2p_common.type_import import InterfaceImportError, import_interface

_KINDS = {"msg": "message", "srv": "service", "action": "action"}


def _split(name: str, kind: str) -> tuple[str, str, str]:
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts):
        raise CliError(
            f"The passed {_KINDS[kind]} type '{name}' is invalid: expected pkg/{kind}/Type or pkg/Type"
        )
    return parts[0], parts[1], parts[2]


def _import(name: str, kind: str) -> Any:
    pkg, ns, iface = _split(name, kind)
    what = _KINDS[kind]
    try:
        return import_interface(pkg, ns, iface)
    except InterfaceImportError as exc:
        if exc.missing_package:
            hint = "is the package built, and is the workspace sourced (source scripts/env.sh)?"
            raise CliError(
                f"The passed {what} type '{name}' is invalid: no interface package {pkg}.{ns} ({hint})"
            ) from None
        fits = {"srv": lambda c: hasattr(c, "Request"), "action": lambda c: hasattr(c, "Goal")}.get(
            kind, lambda c: hasattr(c, "SLOT_TYPES"))
        known = sorted(n for n in dir(exc.module) if n[:1].isupper() and fits(getattr(exc.module, n)))
        raise CliError(
            f"The passed {what} type '{name}' is invalid: {pkg}/{ns} has no {iface}"
            + (f" (it has: {', '.join(known)})" if known else "")
        ) from None
    except ImportError as exc:
        raise CliError(f"The passed {what} type '{name}' is invalid: importing {pkg}.{ns} failed: {exc}") from None


def load_message(name: str) -> type:
    """The message class called ``name`` (``pkg/msg/Type`` or ``pkg/Type``).

    Raises:
        CliError: if the name is malformed, the package or the type does not exist, or the
            type is not a message.
    """
    cls = _import(name, "msg")
    if not hasattr(cls, "SLOT_TYPES"):
        raise CliError(f"The passed type '{name}' is not a message")
    return cls


def load_service(name: str) -> type:
    """The service class called ``name`` (``pkg/srv/Type`` or ``pkg/Type``).

    Raises:
        CliError: if the name is malformed, the package or the type does not exist, or the
            type is not a service.
    """
    cls = _import(name, "srv")
    if not (hasattr(cls, "Request") and hasattr(cls, "Response")):
        raise CliError(f"The passed type '{name}' is not a service")
    return cls


def load_action(name: str) -> type:
    """The action class called ``name`` (``pkg/action/Type`` or ``pkg/Type``).

    Raises:
        CliError: if the name is malformed, the package or the type does not exist, or the
            type is not an action.
    """
    cls = _import(name, "action")
    if not all(hasattr(cls, part) for part in ("Goal", "Result", "Feedback")):
        raise CliError(f"The passed type '{name}' is not an action")
    return cls


def type_name(cls: type) -> str:
    """The full ROS name of a generated class, e.g. ``g2p_msgs/srv/Babble_Request``."""
    parts = cls.__module__.split(".")
    return "/".join([*parts[:2], cls.__name__])


def message_class(namespaces: list[str] | tuple[str, ...], name: str) -> type:
    """The class of a nested message type named by rosidl (``['std_msgs', 'msg']``, ``Header``)."""
    module = importlib.import_module(".".join(namespaces))
    return getattr(module, name)


def constants_of(cls: type) -> dict[str, Any]:
    """The constants a message defines (``Activation`` -> ``{'IDLE': 0, 'BABBLE': 1, ...}``)."""
    for attr, value in vars(type(cls)).items():
        if attr.endswith("__constants") and isinstance(value, dict):
            return dict(value)
    return {}

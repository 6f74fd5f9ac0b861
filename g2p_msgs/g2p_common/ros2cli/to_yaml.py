"""Messages as YAML, in the style of ``ros2 topic echo`` (rosidl_runtime_py's ``message_to_yaml``).

Fields appear in the order of the ``.msg`` file, block style by default, one line per value;
float arrays become plain lists; strings, bytes and sequences longer than ``truncate_length``
are cut and end with ``'...'``. ``no_arr`` and ``no_str`` replace arrays and strings by a short
description, as ``ros2 topic echo --no-arr/--no-str`` do.
"""
from __future__ import annotations

import array
import sys
from typing import Any

import numpy as np
import yaml
from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    BoundedSequence,
    NamespacedType,
)

DEFAULT_TRUNCATE_LENGTH = 128
_ARRAYS = (list, tuple, array.array, np.ndarray)


def message_to_dict(
    msg: Any, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False
) -> dict[str, Any]:
    """A message as nested dicts, lists and Python scalars (field order kept).

    Args:
        msg: any generated ROS message instance.
        truncate_length: cut strings and sequences longer than this (None: never).
        no_arr: describe array fields instead of listing them.
        no_str: describe string fields instead of printing them.
    """
    out: dict[str, Any] = {}
    cls = type(msg)
    for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
        out[name] = _plain(getattr(msg, name), slot, truncate_length, no_arr, no_str)
    return out


def _plain(value: Any, slot: Any, truncate: int | None, no_arr: bool, no_str: bool) -> Any:
    if isinstance(value, bytes):
        text = "".join(chr(c) for c in value)
        return text[:truncate] + "..." if truncate is not None and len(text) > truncate else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:truncate] + "..." if truncate is not None and len(value) > truncate else value
    if isinstance(value, _ARRAYS):
        if no_arr and slot is not None:
            return _describe_array(value, slot)
        items = list(value)
        cut = truncate is not None and len(items) > truncate
        if cut:
            items = items[:truncate]
        plain = [_plain(v, None, truncate, no_arr, no_str) for v in items]
        return [*plain, "..."] if cut else plain
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, dict):
        return {k: _plain(v, None, truncate, no_arr, no_str) for k, v in value.items()}
    return message_to_dict(value, truncate_length=truncate, no_arr=no_arr, no_str=no_str)


def _describe_array(value: Any, slot: Any) -> str:
    if not isinstance(slot, AbstractNestedType):
        return f"<sequence length: {len(value)}>"
    elem = _elem_name(slot.value_type)
    if isinstance(slot, Array):
        return f"<array type: {elem}[{slot.size}]>"
    if isinstance(slot, BoundedSequence):
        return f"<sequence type: {elem}[{slot.maximum_size}], length: {len(value)}>"
    return f"<sequence type: {elem}, length: {len(value)}>"


def _elem_name(t: Any) -> str:
    """Element type names as ros2cli's --no-arr prints them (IDL names: ``double``, ``string``)."""
    if isinstance(t, BasicType):
        return t.typename
    if isinstance(t, AbstractString):
        return "string"
    if isinstance(t, AbstractWString):
        return "wstring"
    if isinstance(t, NamespacedType):
        return "/".join(t.namespaced_name())
    return "unknown"


def message_to_yaml(
    msg: Any,
    *,
    truncate_length: int | None = None,
    no_arr: bool = False,
    no_str: bool = False,
    flow_style: bool = False,
) -> str:
    """A message as one YAML document (ends with a newline), like ``ros2 topic echo`` prints it."""
    data = message_to_dict(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.safe_dump(
        data, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style, sort_keys=False
    )

"""Fill a ROS message from a YAML mapping, as ``ros2 topic pub`` and ``ros2 service call`` do.

The rules follow ros2cli (rosidl_runtime_py's ``set_message_fields``):

- a mapping sets the named fields and leaves the others at their defaults; nested messages
  are mappings too, arrays and sequences are lists (of numbers, strings or mappings);
- an integer fills a float field (``{duration: 10}`` gives 10.0); numeric strings are
  converted like ``float()`` / ``int()`` do;
- with ``expand_header_auto``, ``header: auto`` gives a Header stamped at publish time, and
  with ``expand_time_now``, a ``builtin_interfaces/Time`` field given ``now`` is stamped then
  (the returned setters do the stamping).

Stricter than ros2cli, because the Jazzy message classes do not check their fields (the
``ROS_PYTHON_CHECK_FIELDS`` checks are off by default) and a bad value would otherwise be
truncated or fail later inside serialisation: out-of-range integers, fractional values for
integer fields, wrong array lengths and non-boolean values for bool fields are refused.
One addition: an integer field also takes the name of a constant of its message
(``{mode: BABBLE}`` for ``g2p_msgs/msg/Activation``); a note says that a real ros2cli needs the
number there. Errors are :class:`FieldError` whose text names the field, its type and why, in
the "Failed to populate field: ..." style of ros2cli (the caller adds that prefix).
"""
from __future__ import annotations

import array
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import yaml
from rosidl_parser.definition import (
    AbstractGenericString,
    AbstractNestedType,
    AbstractWString,
    Array,
    BasicType,
    BoundedSequence,
    BoundedString,
    BoundedWString,
    NamespacedType,
)

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.interfaces import constants_of, message_class, type_name

TimeSetter = Callable[[Any], None]

_INT_RANGES: dict[str, tuple[int, int]] = {}
for _bits in (8, 16, 32, 64):
    _INT_RANGES[f"int{_bits}"] = (-(2 ** (_bits - 1)), 2 ** (_bits - 1) - 1)
    _INT_RANGES[f"uint{_bits}"] = (0, 2**_bits - 1)
_INT_RANGES.update({
    "short": _INT_RANGES["int16"], "unsigned short": _INT_RANGES["uint16"],
    "long": _INT_RANGES["int32"], "unsigned long": _INT_RANGES["uint32"],
    "long long": _INT_RANGES["int64"], "unsigned long long": _INT_RANGES["uint64"],
})
_FLOAT_TYPES = ("float", "double", "long double")
_FLOAT32_MAX = 3.4028234663852886e38
# How .msg files spell the IDL basic types, for error messages.
_MSG_NAMES = {"double": "float64", "float": "float32", "boolean": "bool", "octet": "byte"}


class FieldError(ValueError):
    """A YAML value that cannot go into a message; ``str()`` names the field, its type and why."""


class _RefusedError(Exception):
    """A value refused by a scalar converter; the text is the reason."""


_KEEP = object()  # a field left as it is (its value is set later by a time setter)


def ros_type(t: Any) -> str:
    """A rosidl type as a ``.msg`` file writes it: ``float64``, ``string[]``, ``std_msgs/msg/Header``."""
    if isinstance(t, NamespacedType):
        return "/".join([*t.namespaces, t.name])
    if isinstance(t, AbstractNestedType):
        elem = ros_type(t.value_type)
        if isinstance(t, Array):
            return f"{elem}[{t.size}]"
        if isinstance(t, BoundedSequence):
            return f"{elem}[<={t.maximum_size}]"
        return f"{elem}[]"
    if isinstance(t, AbstractGenericString):
        base = "wstring" if isinstance(t, AbstractWString) else "string"
        if isinstance(t, (BoundedString, BoundedWString)):
            return f"{base}<={t.maximum_size}"
        return base
    if isinstance(t, BasicType):
        return _MSG_NAMES.get(t.typename, t.typename)
    return type(t).__name__


def fill_message(
    msg: Any,
    values: Any,
    *,
    expand_header_auto: bool = False,
    expand_time_now: bool = False,
    notes: list[str] | None = None,
) -> list[TimeSetter]:
    """Set the fields of ``msg`` from ``values`` (a mapping parsed from YAML; None means ``{}``).

    Args:
        msg: the message (or service request) to fill in place.
        values: mapping of field names to values, nested for nested messages.
        expand_header_auto: accept ``header: auto`` (a Header stamped by the returned setters).
        expand_time_now: accept ``now`` for Time fields (stamped by the returned setters).
        notes: if given, remarks for the user (e.g. a constant name was used) are appended.

    Returns:
        setters to call with a ``builtin_interfaces/msg/Time`` just before sending, one per
        ``auto`` header or ``now`` stamp (empty if there are none).

    Raises:
        FieldError: if a field does not exist or a value does not fit its field.
    """
    filler = _Filler(expand_header_auto, expand_time_now, notes)
    filler.fill(msg, {} if values is None else values, "")
    return filler.setters


def build_message(
    cls: type, text: str, *, expand_header_auto: bool = True, expand_time_now: bool = True
) -> tuple[Any, list[TimeSetter], list[str]]:
    """A ``cls`` instance filled from the YAML ``text`` of a command line.

    Returns:
        the message, its time setters (see :func:`fill_message`) and notes for the user.

    Raises:
        CliError: "The passed value ..." if ``text`` is not a YAML mapping, "Failed to populate
            field: ..." if a field does not exist or a value does not fit.
    """
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        mark = getattr(exc, "problem_mark", None)
        if mark is not None:
            problem += f" at column {mark.column + 1}" + (f" of line {mark.line + 1}" if mark.line else "")
        raise CliError(
            f"The passed value is not valid YAML ({problem}); quote the whole value, "
            "e.g. '{duration: 10.0, seed: 1}'"
        ) from None
    if values is not None and not isinstance(values, Mapping):
        raise CliError(f"The passed value needs to be a dictionary in YAML format, not {values!r}")
    msg = cls()
    notes: list[str] = []
    try:
        setters = fill_message(
            msg, values, expand_header_auto=expand_header_auto, expand_time_now=expand_time_now, notes=notes
        )
    except FieldError as exc:
        raise CliError(f"Failed to populate field: {exc}") from None
    return msg, setters, notes


class _Filler:
    def __init__(self, header_auto: bool, time_now: bool, notes: list[str] | None) -> None:
        self.header_auto = header_auto
        self.time_now = time_now
        self.notes = notes if notes is not None else []
        self.setters: list[TimeSetter] = []

    def fill(self, msg: Any, values: Any, path: str) -> None:
        cls = type(msg)
        where = f" (at '{path}')" if path else ""
        if not isinstance(values, Mapping):
            raise FieldError(
                f"Value '{values}' is expected to be a dictionary but is a {type(values).__name__}{where}"
            )
        names = list(cls.get_fields_and_field_types())
        slots = dict(zip(names, cls.SLOT_TYPES, strict=True))
        for key, value in values.items():
            if key not in slots:
                listing = f"the fields of {type_name(cls)} are: {', '.join(names)}" if names else (
                    f"{type_name(cls)} has no fields")
                raise FieldError(f"'{cls.__name__}' object has no attribute '{key}'{where}; {listing}")
            sub = f"{path}.{key}" if path else key
            new = self.value(msg, key, slots[key], value, sub)
            if new is not _KEEP:
                setattr(msg, key, new)

    def value(self, owner: Any, key: str, t: Any, value: Any, path: str) -> Any:
        if isinstance(t, NamespacedType):
            return self.nested(owner, key, t, value, path)
        if isinstance(t, AbstractNestedType):
            return self.sequence(owner, key, t, value, path)
        return self.scalar(type(owner), t, value, path)

    def nested(self, owner: Any, key: str | None, t: NamespacedType, value: Any, path: str) -> Any:
        cls = message_class(t.namespaces, t.name)
        if isinstance(value, cls):
            return value
        full = ros_type(t)
        if value == "auto" and full == "std_msgs/msg/Header" and self.header_auto:
            header = cls()
            self.setters.append(lambda stamp: setattr(header, "stamp", stamp))
            return header
        if value == "now" and full == "builtin_interfaces/msg/Time" and self.time_now and key is not None:
            self.setters.append(lambda stamp: setattr(owner, key, stamp))
            return _KEEP
        if not isinstance(value, Mapping):
            fields = ", ".join(cls.get_fields_and_field_types())
            extra = ""
            if full == "std_msgs/msg/Header" and self.header_auto:
                extra = " or 'auto'"
            elif full == "builtin_interfaces/msg/Time" and self.time_now:
                extra = " or 'now'"
            raise FieldError(
                f"field '{path}' ({full}) takes a mapping of its fields ({fields}){extra}, not {value!r}"
            )
        new = cls()
        self.fill(new, value, path)
        return new

    def sequence(self, owner: Any, key: str, t: AbstractNestedType, value: Any, path: str) -> Any:
        if not isinstance(value, (list, tuple, array.array, np.ndarray)):
            raise FieldError(f"field '{path}' ({ros_type(t)}) takes a list, not {value!r}")
        n = len(value)
        if isinstance(t, Array) and n != t.size:
            raise FieldError(f"field '{path}' ({ros_type(t)}) takes exactly {t.size} values, got {n}")
        if isinstance(t, BoundedSequence) and n > t.maximum_size:
            raise FieldError(f"field '{path}' ({ros_type(t)}) takes at most {t.maximum_size} values, got {n}")
        elem = t.value_type
        if isinstance(elem, NamespacedType):
            items = [self.nested(None, None, elem, v, f"{path}[{i}]") for i, v in enumerate(value)]
        else:
            items = [self.scalar(type(owner), elem, v, f"{path}[{i}]") for i, v in enumerate(value)]
        current = getattr(owner, key)
        if isinstance(current, np.ndarray):
            return np.array(items, dtype=current.dtype)
        if isinstance(current, array.array):
            return array.array(current.typecode, items)
        return items

    def scalar(self, owner_cls: type, t: Any, value: Any, path: str) -> Any:
        try:
            if isinstance(t, AbstractGenericString):
                return _as_string(t, value)
            name = t.typename
            if isinstance(value, str) and (name in _INT_RANGES or name in _FLOAT_TYPES):
                consts = constants_of(owner_cls)
                if value in consts:
                    self.notes.append(
                        f"note: {path} = {type_name(owner_cls)}.{value} ({consts[value]}); "
                        "the ros2cli of a full ROS install takes only the number there"
                    )
                    value = consts[value]
            if name in _FLOAT_TYPES:
                return _as_float(name, value)
            if name in _INT_RANGES:
                return _as_int(name, value, constants_of(owner_cls))
            if name == "boolean":
                return _as_bool(value)
            if name == "octet":
                return _as_octet(value)
            if name in ("char", "wchar"):
                return _as_char(name, value)
        except _RefusedError as exc:
            raise FieldError(f"field '{path}' ({ros_type(t)}) cannot take {value!r}: {exc}") from None
        raise FieldError(f"field '{path}' has a type this tool cannot fill ({ros_type(t)})")


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise _RefusedError("a boolean is not a number")
    if isinstance(value, (int, float, np.integer, np.floating)):
        result = float(value)
    elif isinstance(value, str):
        try:
            result = float(value)
        except ValueError:
            raise _RefusedError(f"could not convert string to float: {value!r}") from None
    else:
        raise _RefusedError(f"expected a number, got a {type(value).__name__}")
    if name == "float" and math.isfinite(result) and abs(result) > _FLOAT32_MAX:
        raise _RefusedError("out of the range of float32")
    return result


def _as_int(name: str, value: Any, constants: dict[str, Any]) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise _RefusedError("a boolean is not an integer")
    if isinstance(value, (int, np.integer)):
        result = int(value)
    elif isinstance(value, (float, np.floating)):
        if not float(value).is_integer():
            raise _RefusedError("not an integer")
        result = int(value)
    elif isinstance(value, str):
        try:
            result = int(value)
        except ValueError:
            hint = ""
            if constants:
                hint = "; its message's constants are " + ", ".join(f"{k}={v}" for k, v in constants.items())
            raise _RefusedError(f"invalid literal for int() with base 10: {value!r}{hint}") from None
    else:
        raise _RefusedError(f"expected an integer, got a {type(value).__name__}")
    lo, hi = _INT_RANGES[name]
    if not lo <= result <= hi:
        raise _RefusedError(f"out of the range [{lo}, {hi}]")
    return result


def _as_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    raise _RefusedError("expected true or false")


def _as_octet(value: Any) -> bytes:
    if isinstance(value, bytes) and len(value) == 1:
        return value
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 255:
        return bytes([value])
    raise _RefusedError("expected an integer in [0, 255]")


def _as_char(name: str, value: Any) -> str:
    if isinstance(value, str) and len(value) == 1:
        return value
    top = 255 if name == "char" else 0x10FFFF
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= top:
        return chr(value)
    raise _RefusedError("expected one character")


def _as_string(t: Any, value: Any) -> str:
    if isinstance(value, str):
        result = value
    elif isinstance(value, (bool, int, float)):
        result = str(value)
    elif value is None:
        raise _RefusedError("no value given (write '' for an empty string)")
    else:
        raise _RefusedError(f"expected a string, got a {type(value).__name__}")
    if isinstance(t, (BoundedString, BoundedWString)) and len(result) > t.maximum_size:
        raise _RefusedError(f"longer than {t.maximum_size} characters")
    return result

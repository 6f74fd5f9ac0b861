"""Declare a node's parameters once, from a frozen dataclass, and keep it up to date.

A node describes its parameters as a frozen dataclass whose fields carry defaults (and,
optionally, ``metadata={"doc": ..., "dynamic": True}``). :class:`ParamBinder` declares one
ROS parameter per field, builds the dataclass from the values given at start, checks every
later ``ros2 param set`` with the node's ``validate`` function before it is accepted (a bad
value is refused with the validator's reason), and hands the new dataclass to ``on_change``
after it is accepted. Fields not marked dynamic are read-only after start.

Names: a dataclass with a static method ``param_name(field_name)`` names its parameters by it
(e.g. dotted group names, ``maps.hidden``, which YAML parameter files nest); otherwise each
parameter is named as its field.

Presets: a dataclass with a field ``preset`` and a method ``with_preset(name)`` (returning the
settings with that preset's values on top) gets its ``preset`` parameter declared first; the
preset's values are then the defaults of every other parameter, so that a value given
explicitly (``-p``, a parameter file) overrides the preset and the rest follow it.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

C = TypeVar("C")

_ARRAY_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    int: ParameterType.PARAMETER_INTEGER_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
    bool: ParameterType.PARAMETER_BOOL_ARRAY,
}
_SCALAR_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    str: ParameterType.PARAMETER_STRING,
    bool: ParameterType.PARAMETER_BOOL,
}


def _field_kind(field: dataclasses.Field, default: Any) -> tuple[int, type | None]:
    """ROS parameter type of a field, and the element type for arrays."""
    if isinstance(default, tuple):
        elem = field.metadata.get("elem")
        if elem is None:
            if not default:
                raise TypeError(f"field {field.name}: an empty tuple default needs metadata elem=")
            elem = type(default[0])
        return _ARRAY_TYPES[elem], elem
    return _SCALAR_TYPES[type(default)], None


def _coerce(name: str, value: Any, default: Any, elem: type | None) -> Any:
    """Turn a parameter value into the dataclass field's Python type.

    Whole numbers are accepted where a float is declared (``-p period:=4``), as a user
    expects; anything else of the wrong type is refused.

    Raises:
        ValueError: if the value has the wrong type.
    """
    want = elem if elem is not None else type(default)

    def one(v: Any) -> Any:
        if want is float and isinstance(v, int | float) and not isinstance(v, bool):
            return float(v)
        if isinstance(v, want) and not (want is int and isinstance(v, bool)):
            return v
        raise ValueError(f"parameter {name}: expected {want.__name__}, got {type(v).__name__} {v!r}")

    if elem is not None:
        if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
            raise ValueError(f"parameter {name}: expected a list of {want.__name__}, got {value!r}")
        return tuple(one(v) for v in value)
    return one(value)


class ParamBinder(Generic[C]):
    """Bind a frozen dataclass of settings to a node's ROS parameters.

    Args:
        node: the node that owns the parameters.
        defaults: an instance of the settings dataclass holding the defaults.
        validate: raises ValueError with a reason if a candidate config is not acceptable.
        on_change: called with the new config after a runtime change was accepted.

    Raises:
        ValueError: if the values given at start do not pass ``validate`` (the node should
            not come up with a bad configuration).
    """

    def __init__(
        self,
        node: Node,
        defaults: C,
        validate: Callable[[C], None] | None = None,
        on_change: Callable[[C], None] | None = None,
    ) -> None:
        if not dataclasses.is_dataclass(defaults):
            raise TypeError("defaults must be a dataclass instance")
        self._node = node
        self._validate = validate or (lambda cfg: None)
        self._on_change = on_change
        self._fields: dict[str, tuple[dataclasses.Field, Any, type | None]] = {}  # by parameter name
        namer = getattr(defaults, "param_name", None)
        self._names: dict[str, str] = {}  # field name -> parameter name
        values: dict[str, Any] = {}  # by field name
        fields = list(dataclasses.fields(defaults))
        has_presets = "preset" in {f.name for f in fields} and callable(getattr(defaults, "with_preset", None))
        if has_presets:
            fields.sort(key=lambda f: f.name != "preset")  # the preset first, the rest in their order
        for field in fields:
            if has_presets and field.name != "preset" and values["preset"] != defaults.preset:
                # The preset was declared first: its values are the defaults of the rest.
                defaults = defaults.with_preset(values["preset"])
            default = getattr(defaults, field.name)
            name = namer(field.name) if callable(namer) else field.name
            self._names[field.name] = name
            ptype, elem = _field_kind(field, default)
            dynamic = bool(field.metadata.get("dynamic", False))
            # Float parameters take whole numbers too; their type is checked in _coerce.
            numeric = (elem or type(default)) is float
            descriptor = ParameterDescriptor(
                name=name,
                type=ParameterType.PARAMETER_NOT_SET if numeric else ptype,
                description=field.metadata.get("doc", ""),
                read_only=not dynamic,
                dynamic_typing=numeric,
            )
            declared = node.declare_parameter(
                name, list(default) if elem is not None else default, descriptor
            )
            self._fields[name] = (field, default, elem)
            values[field.name] = _coerce(name, declared.value, default, elem)
        config = dataclasses.replace(defaults, **values)
        self._validate(config)
        self._config: C = config
        self._pending: C | None = None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def param_name(self, field_name: str) -> str:
        """The parameter name of a field of the settings."""
        return self._names[field_name]

    @property
    def config(self) -> C:
        """The current, validated settings."""
        return self._config

    def _candidate(self, params: list[Parameter]) -> C:
        changes = {}
        for p in params:
            if p.name not in self._fields:
                continue  # e.g. use_sim_time, handled by rclpy
            field, default, elem = self._fields[p.name]
            changes[field.name] = _coerce(p.name, p.value, default, elem)
        return dataclasses.replace(self._config, **changes)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        try:
            candidate = self._candidate(params)
            self._validate(candidate)
        except (ValueError, TypeError) as exc:
            self._node.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = candidate
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if self._pending is None or not any(p.name in self._fields for p in params):
            return
        self._config, self._pending = self._pending, None
        if self._on_change is not None:
            self._on_change(self._config)

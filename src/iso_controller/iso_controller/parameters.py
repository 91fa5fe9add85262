"""One way for every node of the suite to declare its parameters: a table, name ->
ParameterSpec, declared in one call. The table is the one place a parameter's default,
description, range and mutability are written; nodes read their values back by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

__all__ = ['ParameterSpec', 'declare_parameters', 'descriptor', 'parameter_type']


@dataclass(frozen=True)
class ParameterSpec:
    """A parameter's declaration. The type follows the default (bool, int, float, str or a
    list of one of them); `bounds` is an inclusive (low, high) range for a number (ROS
    checks it before the node's own validation sees the value); `dynamic_typing` lets a
    parameter take another type than its default's (the controller's `mode`, which YAML
    reads as a boolean when the user writes `off`)."""
    default: Any
    description: str
    bounds: tuple[float, float] | None = None
    read_only: bool = False
    dynamic_typing: bool = False

    def with_default(self, default) -> 'ParameterSpec':
        return ParameterSpec(default, self.description, self.bounds, self.read_only,
                             self.dynamic_typing)


_SCALAR_TYPES = ((bool, ParameterType.PARAMETER_BOOL),       # bool before int: a bool is an int
                 (int, ParameterType.PARAMETER_INTEGER),
                 (float, ParameterType.PARAMETER_DOUBLE),
                 (str, ParameterType.PARAMETER_STRING))
_ARRAY_TYPES = {ParameterType.PARAMETER_BOOL: ParameterType.PARAMETER_BOOL_ARRAY,
                ParameterType.PARAMETER_INTEGER: ParameterType.PARAMETER_INTEGER_ARRAY,
                ParameterType.PARAMETER_DOUBLE: ParameterType.PARAMETER_DOUBLE_ARRAY,
                ParameterType.PARAMETER_STRING: ParameterType.PARAMETER_STRING_ARRAY}


def parameter_type(default) -> int:
    """The ROS parameter type of a default value (TypeError for anything else)."""
    if isinstance(default, (list, tuple)):
        if not default:
            raise TypeError('an empty list default has no element type; give one element')
        return _ARRAY_TYPES[parameter_type(default[0])]
    for python_type, ros_type in _SCALAR_TYPES:
        if isinstance(default, python_type):
            return ros_type
    raise TypeError(f'no ROS parameter type for a default of type {type(default).__name__}')


def descriptor(name: str, spec: ParameterSpec) -> ParameterDescriptor:
    kind = parameter_type(spec.default)
    result = ParameterDescriptor(name=name, type=kind, description=spec.description,
                                 read_only=spec.read_only,
                                 dynamic_typing=spec.dynamic_typing)
    if spec.bounds is not None:
        low, high = spec.bounds
        if kind == ParameterType.PARAMETER_DOUBLE:
            result.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                              to_value=float(high))]
        elif kind == ParameterType.PARAMETER_INTEGER:
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                 step=1)]
        else:
            raise TypeError(f'parameter {name}: a range needs a number (ROS checks no range '
                            f'on {type(spec.default).__name__})')
    return result


def declare_parameters(node, table: Mapping[str, ParameterSpec]) -> dict:
    """Declare every parameter of `table` on `node`; return name -> value (the default, or
    what the launch/params file gave)."""
    values = {}
    for name, spec in table.items():
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        values[name] = node.declare_parameter(name, default, descriptor(name, spec)).value
    return values

"""The parameter table as ROS parameters: descriptors, and values converted both ways.

``ros2 param set`` types values with YAML, so a double parameter may arrive as INTEGER and a curve as
INTEGER_ARRAY; ``widen`` (a pre-set callback) turns them into the declared type before rclpy's type check.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from ..core.params import TABLE, Param

if TYPE_CHECKING:
    from ..core import Scene

ROS_TYPES = {'float': Parameter.Type.DOUBLE, 'int': Parameter.Type.INTEGER, 'bool': Parameter.Type.BOOL,
             'choice': Parameter.Type.STRING, 'choices': Parameter.Type.STRING_ARRAY, 'string': Parameter.Type.STRING,
             'vec3': Parameter.Type.DOUBLE_ARRAY,
             'points': Parameter.Type.DOUBLE_ARRAY}


def runtime_params(scene: Scene) -> list[Param]:
    """The runtime rows of the sections this scene has: an absent effect declares nothing, and neither does
    a key that another section makes meaningless (gravity_center beside an obstacle)."""
    return [p for p in TABLE if p.runtime and scene.has(p.section) and not scene.has(p.meaningless_with or '-')]


def descriptor(param: Param) -> ParameterDescriptor:
    unit = f' [{param.unit}]' if param.unit else ''
    text = f'{param.description}{unit}; allowed: {param.range_text()}'
    if param.kind == 'points':
        text += ' (flat x, y, z triples)'
    d = ParameterDescriptor(name=param.ros_name, type=ROS_TYPES[param.kind].value, description=text,
                            read_only=not param.runtime)
    # Only finite ranges: rqt_reconfigure divides by (max - min). Every float and int row has both bounds.
    if param.kind == 'float' and param.low is not None and param.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(param.low), to_value=float(param.high))]
    if param.kind == 'int' and param.low is not None and param.high is not None:
        d.integer_range = [IntegerRange(from_value=int(param.low), to_value=int(param.high), step=1)]
    if param.kind in ('choice', 'choices'):
        d.additional_constraints = 'one of: ' + ', '.join(param.choices)
    return d


def to_ros(param: Param, value: Any) -> Any:
    """Scene value -> ROS parameter value."""
    if param.kind == 'points':
        return [float(c) for point in value for c in point]
    if param.kind == 'vec3':
        return [float(c) for c in value]
    if param.kind == 'choices':
        return list(value)
    return value


def from_ros(param: Param, value: Any) -> Any:
    """ROS parameter value -> scene value; ValueError says what is wrong and what is allowed."""
    if param.kind == 'points':
        flat = [float(c) for c in value]
        if len(flat) % 3 or len(flat) < 6:
            raise ValueError(f'got {len(flat)} numbers; expected flat x, y, z triples '
                             'of at least 2 points (a multiple of 3, at least 6)')
        return [flat[i:i + 3] for i in range(0, len(flat), 3)]
    if param.kind == 'vec3':
        return [float(c) for c in value]
    if param.kind == 'choices':
        return list(value)
    return value


def widen(parameters: list[Parameter], declared: dict) -> list[Parameter]:
    """Pre-set callback body: INTEGER -> DOUBLE and INTEGER_ARRAY (or empty) -> DOUBLE_ARRAY, as declared."""
    out = []
    for p in parameters:
        want = declared.get(p.name)
        if want == Parameter.Type.DOUBLE and p.type_ == Parameter.Type.INTEGER:
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        elif want == Parameter.Type.DOUBLE_ARRAY and p.type_ in (Parameter.Type.INTEGER_ARRAY,
                                                                 Parameter.Type.BOOL_ARRAY) \
                and (p.type_ == Parameter.Type.INTEGER_ARRAY or len(p.value) == 0):
            p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
        out.append(p)
    return out


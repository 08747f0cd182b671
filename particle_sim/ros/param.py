"""`param`: ros2 param set/get/list/describe/dump/load through the parameter services, for machines without ros2cli.

Values are typed from the command line with YAML exactly as `ros2 param set` types them: `5` is an
INTEGER, `5.0` a DOUBLE, `[0, 0, 0, 1, 0, 0]` an INTEGER_ARRAY, `1e-3` a STRING.
"""
from __future__ import annotations

import argparse
import array
import sys
from typing import Any

import yaml

from ..core.yaml_file import load_yaml

USAGE_EXAMPLES = """examples:
  ros2 run particle_sim param set /simulator k 5        (.venv/bin/param set /simulator k 5 without ROS installed)
  ros2 run particle_sim param get /simulator blend
  ros2 run particle_sim param list /simulator
  ros2 run particle_sim param describe /simulator field_curve
  ros2 run particle_sim param dump /simulator > my_params.yaml
  ros2 run particle_sim param load /simulator my_params.yaml

exit status: 0 on success; 1 when a node does not answer or a parameter could not be set or read."""

TYPE_NAMES = {1: 'boolean', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte array', 6: 'boolean array',
              7: 'integer array', 8: 'double array', 9: 'string array'}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='param', description=__doc__, epilog=USAGE_EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--timeout', type=float, default=10.0, help='seconds to wait for the node (default 10)')
    verbs = p.add_subparsers(dest='verb', required=True)
    for verb, text in (('set', 'set one parameter'), ('get', 'print parameter values'),
                       ('list', 'list the parameter names'), ('describe', 'print type, range and description'),
                       ('dump', 'print all parameters as a --params-file YAML'),
                       ('load', 'set every parameter of a --params-file YAML')):
        sub = verbs.add_parser(verb, help=text, description=text)
        sub.add_argument('node', help='the node, e.g. /simulator')
        if verb == 'set':
            sub.add_argument('name')
            sub.add_argument('value', help='typed by YAML, as ros2 param set does')
        elif verb in ('get', 'describe'):
            sub.add_argument('names', nargs='+')
        elif verb == 'load':
            sub.add_argument('file')
    return p


class ParameterCalls:
    """Blocking calls of one node's parameter services."""

    def __init__(self, node: Any, target: str, timeout: float) -> None:
        self.node, self.target, self.timeout = node, target.rstrip('/') or '/', timeout

    def call(self, srv_type: type, service: str, request: Any) -> Any:
        import rclpy

        client = self.node.create_client(srv_type, f'{self.target}/{service}')
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise LookupError(f'{self.target}/{service}: service not available (is the node running?)')
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.timeout)
        if not future.done():
            raise LookupError(f'{self.target}/{service}: no answer within {self.timeout:g} s')
        return future.result()

    def set(self, parameters: list) -> list:
        from rcl_interfaces.srv import SetParameters

        return self.call(SetParameters, 'set_parameters', SetParameters.Request(parameters=parameters)).results

    def get(self, names: list[str]) -> list:
        from rcl_interfaces.srv import GetParameters

        return self.call(GetParameters, 'get_parameters', GetParameters.Request(names=names)).values

    def names(self) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        return sorted(self.call(ListParameters, 'list_parameters', ListParameters.Request()).result.names)

    def describe(self, names: list[str]) -> list:
        from rcl_interfaces.srv import DescribeParameters

        request = DescribeParameters.Request(names=names)
        return self.call(DescribeParameters, 'describe_parameters', request).descriptors


def typed_parameter(name: str, text: str) -> Any:
    """The rcl_interfaces Parameter that `ros2 param set NAME TEXT` sends."""
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value

    return Parameter(name=name, value=get_parameter_value(string_value=text))


def plain(value: Any) -> Any:
    """A parameter value as plain Python (arrays as lists) for printing and YAML."""
    from rclpy.parameter import parameter_value_to_python

    value = parameter_value_to_python(value)
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, '__len__') else value


# `ros2 param get`'s label of each type (ros2param's get verb), and whether its value is an array.
GET_LABELS = {1: 'Boolean value is:', 2: 'Integer value is:', 3: 'Double value is:', 4: 'String value is:',
              5: 'Byte values are:', 6: 'Boolean values are:', 7: 'Integer values are:', 8: 'Double values are:',
              9: 'String values are:'}
ARRAY_CODES = {5: 'B', 6: None, 7: 'q', 8: 'd', 9: None}  # ros2 prints rclpy's arrays: array('d', [...])


def get_text(value: Any) -> str:
    """One value as `ros2 param get` prints it: 'Double value is: 0.7', "Double values are: array('d', [...])"."""
    if value.type not in GET_LABELS:
        return 'Parameter not set.'
    shown = plain(value)
    if value.type in ARRAY_CODES:
        code = ARRAY_CODES[value.type]
        shown = repr(array.array(code, shown)) if code else repr(list(shown))
    return f'{GET_LABELS[value.type]} {shown}'


def describe_text(d: Any) -> str:
    """A descriptor as `ros2 param describe` prints it (ros2param's describe verb), Constraints block included."""
    lines = [f'Parameter name: {d.name}', f'  Type: {TYPE_NAMES.get(d.type, "not set")}']
    if d.description:
        lines.append(f'  Description: {d.description}')
    lines.append('  Constraints:')
    if d.read_only:
        lines.append('    Read only: true')
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        lines += [f'    Min value: {ranges[0].from_value}', f'    Max value: {ranges[0].to_value}']
        if ranges[0].step:
            lines.append(f'    Step: {ranges[0].step}')
    if d.additional_constraints:
        lines.append(f'    Additional constraints: {d.additional_constraints}')
    return '\n'.join(lines)


def params_file_values(path: str, node: str) -> dict:
    """The ros__parameters that a params file gives ``node`` (its own section and '/**', as ROS reads them)."""
    data = load_yaml(path, 'params') or {}
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of node names')
    values: dict = {}
    for key in ('/**', node.lstrip('/'), '/' + node.lstrip('/')):
        section = data.get(key)
        if isinstance(section, dict):
            values.update(section.get('ros__parameters') or {})
    if not values:
        raise ValueError(f'{path}: no ros__parameters for {node} (sections: {", ".join(map(str, data))})')
    return values


def run(args: argparse.Namespace, calls: ParameterCalls) -> int:
    if args.verb == 'set':
        result = calls.set([typed_parameter(args.name, args.value)])[0]
        reason = f': {result.reason}' if result.reason else ''
        if result.successful:
            print(f'Set parameter successful{reason}')
        else:
            print(f'Setting parameter failed{reason}', file=sys.stderr)
        return 0 if result.successful else 1
    if args.verb == 'get':
        status = 0
        got = calls.get(args.names)
        if len(got) < len(args.names):  # an undeclared name: rclpy answers no value at all, and ros2 says so
            print('Parameter not set', file=sys.stderr)
            return 1
        for name, value in zip(args.names, got):
            print(get_text(value) if len(args.names) == 1 else f'{name}: {get_text(value)}')
            status |= 1 if value.type not in GET_LABELS else 0
        return status
    if args.verb == 'list':
        print('\n'.join(f'  {name}' for name in calls.names()))
        return 0
    if args.verb == 'describe':
        print('\n'.join(describe_text(d) for d in calls.describe(args.names)))
        return 0
    if args.verb == 'dump':
        names = calls.names()
        values = {name: plain(v) for name, v in zip(names, calls.get(names))}
        values.pop('instance', None)  # the simulator's run id: new on every start, never set
        full_name = '/' + calls.target.lstrip('/')  # ros2 param dump: the node's full name, sorted block YAML
        print(yaml.safe_dump({full_name: {'ros__parameters': values}}, default_flow_style=False, sort_keys=True),
              end='')
        return 0
    from rclpy.parameter import Parameter

    values = params_file_values(args.file, calls.target)
    read_only = {d.name for d in calls.describe(list(values)) if d.read_only}
    status = 0
    for name, value in values.items():
        if name in read_only:
            print(f'Set parameter {name} skipped: read-only (give it at start with --params-file)')
            continue
        result = calls.set([Parameter(name, value=value).to_parameter_msg()])[0]
        reason = f': {result.reason}' if result.reason else ''
        if result.successful:
            print(f'Set parameter {name} successful{reason}')
        else:
            print(f'Set parameter {name} failed{reason}', file=sys.stderr)
        status |= 0 if result.successful else 1
    return status


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    import rclpy

    rclpy.init()
    node = rclpy.create_node('particle_sim_param')
    try:
        return run(args, ParameterCalls(node, args.node, args.timeout))
    except (LookupError, ValueError, OSError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())

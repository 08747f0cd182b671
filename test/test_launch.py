"""launch/demo.launch.py without `launch` installed: run it against stand-ins that record what it asks for."""
import ast
import importlib.util
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'demo.launch.py'


class Recorded:
    """Any launch action or substitution: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def launch_description(monkeypatch):
    names = {'launch': ['LaunchDescription'], 'launch.actions': ['DeclareLaunchArgument'],
             'launch.conditions': ['IfCondition'], 'launch.substitutions': ['LaunchConfiguration'],
             'launch_ros': [], 'launch_ros.actions': ['Node']}
    for module_name, classes in names.items():
        module = types.ModuleType(module_name)
        for cls in classes:
            setattr(module, cls, type(cls, (Recorded,), {}))
        monkeypatch.setitem(sys.modules, module_name, module)
    spec = importlib.util.spec_from_file_location('demo_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def entry_points() -> set:
    """The console scripts of setup.py ('simulator = particle_sim.ros.simulator:main' -> 'simulator')."""
    lines = (ROOT / 'setup.py').read_text().splitlines()
    return {line.split('=')[0].strip(" '") for line in lines if line.strip().endswith(":main',")}


def test_launch_file_names_existing_executables_and_parameters(launch_description, ros_context):
    from rclpy.parameter import Parameter

    from particle_sim.ros.controller import ControllerNode
    from particle_sim.ros.simulator import SimulatorNode

    actions = launch_description.args[0]
    arguments = {a.args[0] for a in actions if type(a).__name__ == 'DeclareLaunchArgument'}
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    assert arguments == {'scene', 'use_sim_time', 'record'}
    assert [n.kwargs['executable'] for n in nodes] == ['simulator', 'controller', 'recorder']
    assert {n.kwargs['executable'] for n in nodes} <= entry_points()
    assert all(n.kwargs['package'] == 'particle_sim' for n in nodes)
    assert nodes[2].kwargs['condition'].args[0].args[0] == 'record'  # the recorder only with record:=true
    made = {'simulator': SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value='gas')]),
            'controller': ControllerNode(context=ros_context)}
    try:
        for node in nodes[:2]:
            passed = {key for group in node.kwargs['parameters'] for key in group}
            declared = set(made[node.kwargs['executable']]._parameters)
            assert passed <= declared, (node.kwargs['executable'], passed - declared)
    finally:
        for node in made.values():
            node.destroy_node()


def test_package_xml_depends_on_ros2launch_and_setup_installs_the_launch_file():
    assert '<exec_depend>ros2launch</exec_depend>' in (ROOT / 'package.xml').read_text()
    assert "'share/' + PACKAGE + '/launch'" in (ROOT / 'setup.py').read_text()
    ast.parse(LAUNCH_FILE.read_text())  # valid Python for the launch of a real ROS install

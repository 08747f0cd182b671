"""Test support in one module: small worlds for the engine and stress tests, and for the node tests a
private context, spinning, processes and parameter calls."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import get_parameter_value, parameter_value_to_python

from particle_sim import Scene, World

BOX = 2.0  # side of the box of ``world_of`` [m]


def engine_keys(engine: str) -> dict:
    """The collisions keys of an engine name: a collisions engine, or 'cells' / 'lists' / 'swept' for the fast engine
    with those neighbours."""
    return {'engine': 'fast', 'neighbours': engine} if engine in ('cells', 'lists', 'swept') else {'engine': engine}


def world_of(engine='fast', bounds=None, obstacle=None, restitution=1.0, budget=10**9, rate=30.0, **collisions):
    """A world of r = 0.05 particles with collisions, optionally in a BOX-sided box and around an obstacle.

    ``engine``: a collisions engine, or 'cells' / 'lists' / 'swept' for the fast engine with those neighbours.
    """
    data = {'rate': rate, 'particles': {'radius': 0.05},
            'effects': {'collisions': {**engine_keys(engine), 'restitution': restitution,
                                       'max_events_per_frame': budget, **collisions}}}
    if bounds:
        data['effects']['bounds'] = {'min': [0.0] * 3, 'max': [BOX] * 3, 'mode': bounds}
    if obstacle:
        data['obstacle'] = {'center': [BOX / 2] * 3, 'radius': obstacle}
    return World(Scene.from_dict(data))


def random_layout(seed, n, obstacle=None, radius=0.05):
    """n non-overlapping particles in the box (and outside the obstacle), random velocities."""
    rng = np.random.default_rng(seed)
    positions = []
    while len(positions) < n:
        p = rng.uniform(radius, BOX - radius, 3)
        if obstacle and np.linalg.norm(p - BOX / 2) < obstacle + radius:
            continue
        if all(np.linalg.norm(p - q) >= 2 * radius for q in positions):
            positions.append(p)
    return np.array(positions), rng.normal(0.0, 1.0, (n, 3))

def spin_until(executor, condition, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError('condition not met in time')
        executor.spin_once(timeout_sec=0.05)


def start_node(executable, *ros_args):
    command = [str(Path(sys.executable).with_name(executable)), '--ros-args', *ros_args]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED='1'))


def interrupt(process, sig=signal.SIGINT):
    process.send_signal(sig)
    output, _ = process.communicate(timeout=30)
    return process.returncode, output


def call(node, srv_type, name, request, timeout=60.0, attempt=5.0):
    """Call a service and wait for the answer. A request sent while discovery still shows a server that was
    just killed can be lost, so each attempt waits ``attempt`` seconds and the request goes out again."""
    deadline = time.monotonic() + timeout
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while True:
            client = node.create_client(srv_type, name)
            try:
                assert client.wait_for_service(timeout_sec=max(deadline - time.monotonic(), 0.1)), \
                    f'{name} not available'
                future = client.call_async(request)
                executor.spin_until_future_complete(future, timeout_sec=attempt)
                if future.done():
                    return future.result()
            finally:
                node.destroy_client(client)
            assert time.monotonic() < deadline, f'{name}: no answer in {timeout} s'
    finally:
        executor.remove_node(node)


def ros2_param_set(node, target, name, text):
    """Exactly what `ros2 param set TARGET NAME TEXT` sends: the value typed by YAML."""
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=get_parameter_value(string_value=text))])
    return call(node, SetParameters, f'{target}/set_parameters', request).results[0]


def ros2_param_get(node, target, name):
    values = call(node, GetParameters, f'{target}/get_parameters', GetParameters.Request(names=[name])).values
    return parameter_value_to_python(values[0])

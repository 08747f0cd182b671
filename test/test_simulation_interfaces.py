"""The simulation_interfaces services, generated here by `make simulation-interfaces` (make test builds it first)
and loaded through the workspace's setup.sh, as a user would: a simulator and a client in one process."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / '.build' / 'simulation_interfaces' / 'install' / 'setup.sh'

# Run in a child process: the generated libraries load only with the LD_LIBRARY_PATH that setup.sh sets.
CLIENT = r'''
import json, sys
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from simulation_interfaces.msg import Result, SimulationState, SimulatorFeatures
from simulation_interfaces.srv import (GetSimulationState, GetSimulatorFeatures, ResetSimulation,
                                       SetSimulationState, StepSimulation)
from particle_sim.ros.simulator import SimulatorNode

rclpy.init()
simulator = SimulatorNode(parameter_overrides=[Parameter('scene', value='gas')])
probe = rclpy.create_node('probe')
executor = MultiThreadedExecutor(num_threads=4)
executor.add_node(simulator)
executor.add_node(probe)
out = {}

def call(kind, name, request):
    client = probe.create_client(kind, f'/{name}')
    assert client.wait_for_service(timeout_sec=20), name
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=20)
    return future.result()

def state():
    return call(GetSimulationState, 'get_simulation_state', GetSimulationState.Request()).state.state

def set_state(target):
    return call(SetSimulationState, 'set_simulation_state',
                SetSimulationState.Request(state=SimulationState(state=target))).result.result

def step(steps):
    result = call(StepSimulation, 'step_simulation', StepSimulation.Request(steps=steps)).result
    return result.result, result.error_message

executor.spin_until_future_complete(rclpy.task.Future(), timeout_sec=0.5)  # a few frames run
features = call(GetSimulatorFeatures, 'get_simulator_features', GetSimulatorFeatures.Request()).features
out['features'] = sorted(name for name in dir(SimulatorFeatures) if name.isupper()
                         and getattr(SimulatorFeatures, name) in list(features.features))
out['playing'] = state() == SimulationState.STATE_PLAYING
out['step_while_playing'] = step(1)[0] == Result.RESULT_INCORRECT_STATE
out['pause'] = set_state(SimulationState.STATE_PAUSED) == Result.RESULT_OK
out['pause_again'] = set_state(SimulationState.STATE_PAUSED) == SetSimulationState.Response.ALREADY_IN_TARGET_STATE
frame = simulator.world.frame
out['step_7'] = step(7)[0] == Result.RESULT_OK
out['frames_stepped'] = simulator.world.frame - frame
out['step_too_many'] = step(10**9)
out['stop'] = set_state(SimulationState.STATE_STOPPED) == Result.RESULT_OK
out['stopped'] = state() == SimulationState.STATE_STOPPED and simulator.world.frame == 0 and simulator.paused
out['stopped_to_paused'] = set_state(SimulationState.STATE_PAUSED) == Result.RESULT_OK and \
    state() == SimulationState.STATE_PAUSED
step(3)
out['frame_before_reset'] = simulator.world.frame
reset = call(ResetSimulation, 'reset_simulation', ResetSimulation.Request(scope=ResetSimulation.Request.SCOPE_ALL))
out['reset'] = reset.result.result == Result.RESULT_OK and simulator.world.frame == 0
partial = call(ResetSimulation, 'reset_simulation', ResetSimulation.Request(scope=ResetSimulation.Request.SCOPE_TIME))
out['reset_time_only'] = partial.result.result == Result.RESULT_FEATURE_UNSUPPORTED
out['play'] = set_state(SimulationState.STATE_PLAYING) == Result.RESULT_OK
executor.spin_until_future_complete(rclpy.task.Future(), timeout_sec=0.5)
out['runs_again'] = simulator.world.frame > 0 and state() == SimulationState.STATE_PLAYING
out['quit'] = set_state(SimulationState.STATE_QUITTING) == Result.RESULT_FEATURE_UNSUPPORTED
executor.shutdown()
simulator.destroy_node()
probe.destroy_node()
rclpy.shutdown()
print('RESULT ' + json.dumps(out))
'''


def sourced(setup: Path) -> dict:
    """The environment after `. setup.sh`."""
    printed = subprocess.run(['sh', '-c', f'. {setup} && env -0'], capture_output=True, check=True).stdout
    return dict(line.split('=', 1) for line in printed.decode().split('\0') if '=' in line)


@pytest.mark.slow
def test_the_standard_simulation_services_drive_the_simulator():
    assert SETUP.is_file(), f'{SETUP} is missing: `make simulation-interfaces` builds it (make test does)'
    env = dict(sourced(SETUP), PYTHONUNBUFFERED='1')
    assert 'simulation_interfaces' not in os.environ.get('PYTHONPATH', '')  # this process does not have it
    result = subprocess.run([sys.executable, '-c', CLIENT], env=env, capture_output=True, text=True, timeout=180)
    lines = [line for line in result.stdout.splitlines() if line.startswith('RESULT ')]
    assert result.returncode == 0 and lines, result.stdout + result.stderr
    out = json.loads(lines[0].removeprefix('RESULT '))
    assert out.pop('features') == sorted(['SIMULATION_RESET', 'SIMULATION_STATE_GETTING', 'SIMULATION_STATE_SETTING',
                                          'SIMULATION_STATE_PAUSE', 'STEP_SIMULATION_SINGLE',
                                          'STEP_SIMULATION_MULTIPLE'])
    assert out.pop('frames_stepped') == 7
    code, message = out.pop('step_too_many')
    assert code == 4 and 'at most 10000' in message  # RESULT_OPERATION_FAILED
    assert out.pop('frame_before_reset') == 3
    assert all(out.values()), out

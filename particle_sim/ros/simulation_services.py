"""The ROS simulation standard (simulation_interfaces, as Gazebo, Isaac Sim and O3DE serve it) over the
simulator's own controls: GetSimulatorFeatures, GetSimulationState, SetSimulationState, StepSimulation and
ResetSimulation, in the simulator's namespace. Served where the package is importable: a ROS install with
ros-jazzy-simulation-interfaces, or here after `make simulation-interfaces`. Particles are not entities, so
the entity services are not offered (spawn with ~/spawn)."""
from __future__ import annotations

from typing import Any

try:
    from simulation_interfaces.msg import Result, SimulationState, SimulatorFeatures
    from simulation_interfaces.srv import (
        GetSimulationState,
        GetSimulatorFeatures,
        ResetSimulation,
        SetSimulationState,
        StepSimulation,
    )
except ImportError:  # not installed: the simulator runs without them
    AVAILABLE = False
else:
    AVAILABLE = True

MAX_STEPS = 10_000  # frames one StepSimulation may advance: the world is held while they run


def serve_simulation_interfaces(node: Any) -> StandardServices | None:
    """The standard services on ``node`` (the simulator), or None when the package is not importable."""
    return StandardServices(node) if AVAILABLE else None


class StandardServices:
    """Maps the standard's states onto the simulator: PLAYING is running, PAUSED is paused, STOPPED is paused
    at frame 0 after a SetSimulationState(STOPPED) (which pauses and resets)."""

    FEATURES = ('SIMULATION_RESET', 'SIMULATION_STATE_GETTING', 'SIMULATION_STATE_SETTING',
                'SIMULATION_STATE_PAUSE', 'STEP_SIMULATION_SINGLE', 'STEP_SIMULATION_MULTIPLE')

    def __init__(self, node: Any) -> None:
        self.node = node
        self.stopped_world: Any = None  # the world a stop made, while it stays paused at frame 0
        group = node.control_group
        node.create_service(GetSimulatorFeatures, 'get_simulator_features', self.features, callback_group=group)
        node.create_service(GetSimulationState, 'get_simulation_state', self.get_state, callback_group=group)
        node.create_service(SetSimulationState, 'set_simulation_state', self.set_state, callback_group=group)
        node.create_service(StepSimulation, 'step_simulation', self.step, callback_group=group)
        node.create_service(ResetSimulation, 'reset_simulation', self.reset, callback_group=group)

    def state(self) -> int:
        node = self.node
        if node.paused and node.world is self.stopped_world and node.world.frame == 0:
            return SimulationState.STATE_STOPPED
        return SimulationState.STATE_PAUSED if node.paused else SimulationState.STATE_PLAYING

    @staticmethod
    def result(response: Any, code: int, message: str = '') -> Any:
        response.result.result, response.result.error_message = code, message
        return response

    def features(self, request: Any, response: Any) -> Any:
        response.features.features = [getattr(SimulatorFeatures, name) for name in self.FEATURES]
        response.features.custom_info = ('particle_sim: particles are not entities; spawn them with ~/spawn '
                                         '(sensor_msgs/PointCloud2), tune with parameters')
        return response

    def get_state(self, request: Any, response: Any) -> Any:
        response.state.state = self.state()
        return self.result(response, Result.RESULT_OK)

    def set_state(self, request: Any, response: Any) -> Any:
        target, now = request.state.state, self.state()
        if target == now:
            return self.result(response, SetSimulationState.Response.ALREADY_IN_TARGET_STATE)
        if target == SimulationState.STATE_PLAYING:
            self.node.resume()
        elif target == SimulationState.STATE_PAUSED:
            self.node.pause()
            self.stopped_world = None  # paused from stopped: frame 0, paused, no longer "stopped"
        elif target == SimulationState.STATE_STOPPED:
            self.node.pause()
            self.node.reset()
            self.stopped_world = self.node.world
        elif target == SimulationState.STATE_QUITTING:
            return self.result(response, Result.RESULT_FEATURE_UNSUPPORTED,
                               'quitting is not offered: stop the process (Ctrl-C or SIGTERM)')
        else:
            return self.result(response, SetSimulationState.Response.INCORRECT_TRANSITION,
                               f'state {target}: this simulator has one world, always loaded')
        return self.result(response, Result.RESULT_OK)

    def step(self, request: Any, response: Any) -> Any:
        if request.steps > MAX_STEPS:
            return self.result(response, Result.RESULT_OPERATION_FAILED,
                               f'steps {request.steps}: at most {MAX_STEPS} a call')
        if not self.node.paused:
            return self.result(response, Result.RESULT_INCORRECT_STATE, 'the simulation is playing: pause it first')
        success, message = self.node.step(request.steps)
        return self.result(response, Result.RESULT_OK if success else Result.RESULT_INCORRECT_STATE, message)

    def reset(self, request: Any, response: Any) -> Any:
        if request.scope not in (ResetSimulation.Request.SCOPE_DEFAULT, ResetSimulation.Request.SCOPE_ALL):
            return self.result(response, Result.RESULT_FEATURE_UNSUPPORTED,
                               f'scope {request.scope}: only SCOPE_ALL (the scene again from t = 0, current '
                               'parameters) is offered')
        _, message = self.node.reset()
        return self.result(response, Result.RESULT_OK, message)

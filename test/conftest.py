"""Test isolation: each run gets its own ROS domain, discovery stays on this machine. Under CI (CI set, as
.ci/run is run) hypothesis draws the same examples every run, so a red run is reproducible; elsewhere it
explores new ones each run."""
import os
import random

import pytest
from hypothesis import settings

settings.register_profile('ci', derandomize=True, print_blob=True)
settings.load_profile('ci' if os.environ.get('CI') else 'default')

os.environ['ROS_DOMAIN_ID'] = os.environ.get('PARTICLE_SIM_TEST_DOMAIN') or str(random.Random().randint(1, 101))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


@pytest.fixture
def ros_context():
    """A private rclpy context for nodes run in the test process."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def client_node():
    """A node in its own context, to call services of node processes."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_client', context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)

"""Test isolation: each run gets its own ROS domain, discovery stays on this machine."""
import os
import random

os.environ['ROS_DOMAIN_ID'] = os.environ.get('PARTICLE_SIM_TEST_DOMAIN') or str(random.Random().randint(1, 101))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

"""play: a recorded bag published again at its recorded pace, with its QoS, and /clock from its timeline."""
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from std_msgs.msg import String
from support import interrupt, spin_until

from particle_sim.bag import BagWriter

T0 = 1_700_000_000 * 10**9  # [ns] the bag's first stamp
STEP = 50_000_000  # [ns] 20 messages a second
COUNT = 40
PLAY = str(Path(sys.executable).with_name('play'))


def reliable_qos() -> Qos:
    zero = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=7, reliability=QosReliability.RELIABLE,
               durability=QosDurability.VOLATILE, deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)


@pytest.fixture
def bag(tmp_path):
    writer = BagWriter(tmp_path / 'bag', 'zstd')
    channel = writer.add_topic('/chatter', 'std_msgs/msg/String', [reliable_qos()])
    other = writer.add_topic('/other', 'std_msgs/msg/String', [reliable_qos()])
    for i in range(COUNT):
        writer.write(channel, T0 + i * STEP, serialize_message(String(data=f'frame {i}')))
        writer.write(other, T0 + i * STEP, serialize_message(String(data='other')))
    writer.close()
    return tmp_path / 'bag'


def receive(client_node, command, seconds=20.0, use_sim_time=False):
    """Start play, collect /chatter (and, under use_sim_time, the node clock at each message) until it exits."""
    received = []
    node = rclpy.create_node('listener', context=client_node.context,
                             parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    node.create_subscription(String, '/chatter', lambda m: received.append(
        (time.monotonic(), m.data, node.get_clock().now().nanoseconds)), qos)
    others = []
    node.create_subscription(String, '/other', others.append, qos)
    executor = SingleThreadedExecutor(context=client_node.context)
    executor.add_node(node)
    process = subprocess.Popen([PLAY, *command], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        spin_until(executor, lambda: node.count_publishers('/chatter') > 0 or process.poll() is not None, 30.0)
        discovered = node.count_publishers('/chatter') > 0
        if discovered:
            offered = node.get_publishers_info_by_topic('/chatter')[0].qos_profile
            assert offered.reliability == ReliabilityPolicy.RELIABLE  # as stored in the bag
            deadline = time.monotonic() + seconds
            while process.poll() is None and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            for _ in range(20):
                executor.spin_once(timeout_sec=0.01)
    finally:
        code, output = interrupt(process) if process.poll() is None else (process.returncode,
                                                                          process.communicate()[0])
        executor.shutdown()
        node.destroy_node()
    assert discovered, f'play ended (exit {code}) before its publisher was discovered: {output}'
    return received, others, code, output


@pytest.mark.slow
def test_play_publishes_every_message_in_order_at_the_recorded_pace(client_node, bag):
    # --delay: with 1.5 s a clean-clone run on a loaded machine lost the first 18 messages to discovery
    received, others, code, output = receive(client_node, [str(bag), '--topics', '/chatter', '--delay', '5.0'])
    assert code == 0 and f'played {COUNT} messages' in output, output
    assert [text for _, text, _ in received] == [f'frame {i}' for i in range(COUNT)]
    span = received[-1][0] - received[0][0]
    recorded = (COUNT - 1) * STEP * 1e-9
    assert abs(span - recorded) < 0.1 * recorded, (span, recorded)
    assert not others  # --topics


@pytest.mark.slow
def test_play_at_twice_the_rate_with_clock_drives_a_sim_time_node(client_node, bag):
    # --delay: the played part lasts under a second; discovery took over 2 s on a loaded machine
    received, _, code, output = receive(client_node, [str(bag), '--rate', '2', '--clock', '100', '--start', '0.5',
                                                      '--delay', '5.0'], use_sim_time=True)
    assert code == 0, output
    stamps = [(wall, sim) for wall, _, sim in received if sim > 0]
    assert [text for _, text, _ in received] == [f'frame {i}' for i in range(10, COUNT)]  # 0.5 s skipped
    span = received[-1][0] - received[0][0]
    assert abs(span - (COUNT - 11) * STEP * 1e-9 / 2) < 0.1 * (COUNT - 11) * STEP * 1e-9 / 2, span
    assert len(stamps) > COUNT // 2
    sims = [sim for _, sim in stamps]
    assert T0 + 9 * STEP <= sims[0] and sims[-1] <= T0 + COUNT * STEP  # the listener's clock is the bag's
    assert sims == sorted(sims)


def test_play_refuses_what_it_cannot_play(tmp_path, bag):
    missing = subprocess.run([PLAY, str(tmp_path / 'nope')], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and 'not a bag folder' in missing.stderr
    topics = subprocess.run([PLAY, str(bag), '--topics', '/nope'], capture_output=True, text=True, timeout=60)
    assert topics.returncode == 1 and 'error: --topics: /nope not in' in topics.stderr


@pytest.mark.slow
def test_ctrl_c_stops_a_looping_play_cleanly(bag):
    process = subprocess.Popen([PLAY, str(bag), '--loop', '--rate', '4'], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    time.sleep(3.0)  # past the end of the bag (0.5 s at 4x): it loops
    code, output = interrupt(process)
    assert code == 0 and 'stopped after' in output and 'Traceback' not in output, output
    assert int(output.split('stopped after ')[1].split()[0]) > 2 * COUNT  # it went round more than once

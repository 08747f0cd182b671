"""Bags as rosbag2 users meet them: compression, crashes, full disks, stalls and namespaces."""
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from support import interrupt, spin_until, start_node
from visualization_msgs.msg import MarkerArray

from particle_sim.bag import BagWriter, reindex
from particle_sim.ros.markers import frame_of
from particle_sim.ros.qos import PARTICLES_QOS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def clock_at(seconds: int) -> Clock:
    message = Clock()
    message.clock.sec = seconds
    return message


def bag_messages(bag: Path) -> list:
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        return [(c.topic, t, raw) for c, t, raw in reader.messages()]


def wait_for_recorder(process, bag: Path, timeout=60.0):
    """Until the recorder has opened its bag and put its first frames on disk (it writes a chunk at least once a
    second): a fixed wait for discovery was too short where the simulator took seconds to start."""
    deadline = time.monotonic() + timeout
    while not list(bag.glob('*.mcap')):
        assert time.monotonic() < deadline and process.poll() is None, 'recorder did not start'
        time.sleep(0.1)
    path = next(bag.glob('*.mcap'))
    opened = path.stat().st_size
    while path.stat().st_size <= opened:
        assert time.monotonic() < deadline and process.poll() is None, 'the recorder wrote no frame'
        time.sleep(0.1)


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_each_compression_is_read_back_by_rosbags_and_by_mcap(tmp_path, compression):
    from mcap.reader import make_reader

    writer = BagWriter(tmp_path / 'bag', compression)
    channel = writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [])
    for i in range(500):
        writer.write(channel, i, serialize_message(clock_at(i)))
    writer.close()
    assert [TYPESTORE.deserialize_cdr(raw, 'rosgraph_msgs/msg/Clock').clock.sec
            for _, _, raw in bag_messages(tmp_path / 'bag')] == list(range(500))
    with next((tmp_path / 'bag').glob('*.mcap')).open('rb') as stream:
        reader = make_reader(stream)
        assert sum(1 for _ in reader.iter_messages()) == 500
        chunks = reader.get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {'' if compression == 'none' else compression}


def test_reindex_keeps_every_complete_chunk_of_a_cut_file(tmp_path):
    cut_bag(tmp_path / 'bag')  # the end of the last chunk is gone, and there is no summary
    with pytest.raises(Exception, match='metadata'):  # rosbags refuses a folder without metadata.yaml
        bag_messages(tmp_path / 'bag')
    assert reindex(tmp_path / 'bag') == {'/clock': 199}
    assert len(bag_messages(tmp_path / 'bag')) == 199


def cut_bag(folder: Path, messages: int = 200) -> Path:
    """A bag of ``messages`` /clock messages, a chunk each, whose last chunk and summary a crash cut off."""
    writer = BagWriter(folder, 'zstd', flush_seconds=0.0)
    channel = writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [])
    for i in range(messages):
        writer.write(channel, i, serialize_message(clock_at(i)))
    path = next(folder.glob('*.mcap'))
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 50])
    return path


def test_reindex_in_place_needs_no_room_beyond_the_cut_file(tmp_path):
    """The file may not grow by a byte (RLIMIT_FSIZE at its size stands in for a full disk): the summary that
    fits is written, and where none does the newest records make room; no copy is written."""
    path = cut_bag(tmp_path / 'bag')
    size = path.stat().st_size
    script = ('import resource, sys; from pathlib import Path; from particle_sim.bag import reindex; '
              f'resource.setrlimit(resource.RLIMIT_FSIZE, ({size}, {size})); '
              f'print(reindex(Path({str(tmp_path / "bag")!r})))')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert path.stat().st_size <= size
    assert sorted(p.name for p in (tmp_path / 'bag').iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    seconds = [TYPESTORE.deserialize_cdr(raw, 'rosgraph_msgs/msg/Clock').clock.sec
               for _, _, raw in bag_messages(tmp_path / 'bag')]
    assert seconds == list(range(len(seconds))) and len(seconds) >= 190, len(seconds)


def test_reindex_to_an_output_folder_leaves_the_bag_as_it_was(tmp_path):
    path = cut_bag(tmp_path / 'bag')
    data = path.read_bytes()
    result = subprocess.run([str(Path(sys.executable).with_name('reindex')), str(tmp_path / 'bag'), '--output',
                             str(tmp_path / 'fixed'), '--compression', 'lz4'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'fixed: reindexed (/clock: 199)' in result.stdout
    assert path.read_bytes() == data and not (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert len(bag_messages(tmp_path / 'fixed')) == 199
    again = subprocess.run([str(Path(sys.executable).with_name('reindex')), str(tmp_path / 'bag'), '--output',
                            str(tmp_path / 'fixed')], capture_output=True, text=True, timeout=60)
    assert again.returncode == 1 and again.stderr.startswith('error:') and 'exists' in again.stderr


@pytest.mark.slow
def test_a_recorder_killed_at_a_random_moment_loses_at_most_about_a_second(client_node, tmp_path):
    bag = tmp_path / 'bag'
    frames_seen = []
    client_node.create_subscription(MarkerArray, '/particles', lambda data: frames_seen.append(frame_of(data)),
                                    PARTICLES_QOS, raw=True)
    executor = SingleThreadedExecutor(context=client_node.context)
    executor.add_node(client_node)
    simulator = start_node('simulator', '-p', 'scene:=gas')
    recorder = start_node('recorder', '-p', f'output:={bag}', '-p', "topics:=['/particles']")
    try:
        wait_for_recorder(recorder, bag)
        deadline = time.monotonic() + 120  # a cold numba cache: the simulator compiles before its first frame
        while len(frames_seen) < 30:
            assert time.monotonic() < deadline, 'no frames from the simulator'
            executor.spin_once(timeout_sec=0.05)
        deadline = time.monotonic() + 2.0 + 2.0 * random.Random().random()
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        recorder.kill()
        recorder.wait()
        last_seen = frames_seen[-1]
    finally:
        interrupt(simulator)
        executor.remove_node(client_node)
    result = subprocess.run([str(Path(sys.executable).with_name('reindex')), str(bag)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    frames = [frame_of(raw) for _, _, raw in bag_messages(bag)]
    assert frames == sorted(frames) and len(frames) > 30
    lost = last_seen - frames[-1]
    assert lost <= 45, f'{lost} frames lost at the end (30 Hz: flushes once a second)'


@pytest.mark.slow
def test_a_full_disk_ends_the_recorder_with_one_line_and_the_bag_stays_recoverable(tmp_path):
    bag = tmp_path / 'bag'
    limit = 2_500_000  # RLIMIT_FSIZE stands in for a full disk: writes past it fail with EFBIG

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    simulator = start_node('simulator', '-p', 'scene:=gas')
    recorder = subprocess.Popen([str(Path(sys.executable).with_name('recorder')), '--ros-args', '-p',
                                 f'output:={bag}', '-p', 'compression:=none', '-p', "topics:=['/particles']"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=limited)
    try:
        output, _ = recorder.communicate(timeout=90)
    finally:
        interrupt(simulator)
    assert recorder.returncode == 1, output
    assert 'Traceback' not in output
    errors = [line for line in output.splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and 'cannot write' in errors[0] and '--reindex' in errors[0], output
    reindex(bag)
    assert len(bag_messages(bag)) > 0


@pytest.mark.slow
def test_an_unwritable_output_is_one_clear_line(tmp_path):
    recorder = start_node('recorder', '-p', 'output:=/proc/particle_sim/bag')
    output, _ = recorder.communicate(timeout=60)
    assert recorder.returncode == 1 and 'Traceback' not in output, output
    assert output.strip().splitlines()[-1].startswith('error: output /proc/particle_sim/bag'), output


@pytest.mark.slow
def test_a_stalled_recorder_reports_the_gap(tmp_path):
    bag = tmp_path / 'bag'
    simulator = start_node('simulator', '-p', 'scene:=gas')
    recorder = start_node('recorder', '-p', f'output:={bag}', '-p', "topics:=['/particles']")
    try:
        wait_for_recorder(recorder, bag)
        recorder.send_signal(signal.SIGSTOP)
        time.sleep(3.0)
        recorder.send_signal(signal.SIGCONT)
        time.sleep(2.0)
    finally:
        code, output = interrupt(recorder)
        interrupt(simulator)
    assert code == 0, output
    assert 'frames missing' in output, output
    frames = np.array([frame_of(raw) for _, _, raw in bag_messages(bag)])
    assert np.any(np.diff(frames) > 1)  # the bag has the gap the log named


@pytest.mark.slow
def test_two_simulators_in_namespaces_record_apart(client_node, tmp_path):
    """Each recorder keeps its own namespace's particles and the shared /diagnostics of both simulators. The
    recording goes on until both simulators' diagnostics reach this node, then 3 s more (3 each at 1 Hz): a fixed
    2 s after the first frames missed the other simulator's where discovery across four processes was slow."""
    from diagnostic_msgs.msg import DiagnosticArray

    both = {'particle_sim: /a/simulator', 'particle_sim: /b/simulator'}
    seen: set = set()
    client_node.create_subscription(DiagnosticArray, '/diagnostics',
                                    lambda message: seen.update(status.name for status in message.status), 10)
    executor = SingleThreadedExecutor(context=client_node.context)
    executor.add_node(client_node)
    processes = []
    for ns in ('a', 'b'):
        processes.append(start_node('simulator', '-r', f'__ns:=/{ns}', '-p', 'scene:=gas'))
        processes.append(start_node('recorder', '-r', f'__ns:=/{ns}', '-p', f'output:={tmp_path / ns}'))
    try:
        for index, ns in enumerate(('a', 'b')):
            wait_for_recorder(processes[2 * index + 1], tmp_path / ns)
        spin_until(executor, lambda: both <= seen, timeout=60.0)
        time.sleep(3.0)
    finally:
        results = [interrupt(p) for p in processes[1::2]] + [interrupt(p) for p in processes[0::2]]
    assert all(code == 0 for code, _ in results), results
    for ns in ('a', 'b'):
        topics = {topic for topic, _, _ in bag_messages(tmp_path / ns)}
        assert f'/{ns}/particles' in topics and '/diagnostics' in topics, topics
        with AnyReader([tmp_path / ns], default_typestore=TYPESTORE) as reader:
            names = {status.name for c, _, raw in reader.messages() if c.topic == '/diagnostics'
                     for status in reader.deserialize(raw, c.msgtype).status}
        assert both <= names  # told apart


class WarningsOf:
    """Stands in for a node's logger and keeps what it is told to warn."""

    def __init__(self, logger):
        self.logger, self.warnings = logger, []

    def warn(self, text, **kwargs):
        self.warnings.append(text)

    def __getattr__(self, name):
        return getattr(self.logger, name)


@pytest.mark.parametrize('frames_arrive', [False, True])
def test_the_recorder_warns_when_the_simulator_advances_and_no_frames_arrive(ros_context, tmp_path, frames_arrive):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from particle_sim.ros.recorder import RecorderNode

    simulator = rclpy.create_node('simulator', context=ros_context)  # its frames advance; it publishes them or not
    particles = simulator.create_publisher(MarkerArray, '/particles', PARTICLES_QOS)
    diagnostics = simulator.create_publisher(DiagnosticArray, '/diagnostics', 10)
    recorder = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'bag')), Parameter('topics', value=['/particles'])])
    logger = WarningsOf(recorder.get_logger())
    recorder.get_logger = lambda: logger
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    executor.add_node(recorder)
    frame = 0

    def advance():
        nonlocal frame
        frame += 30
        diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(
            name='particle_sim: /simulator', hardware_id='particle_sim',
            values=[KeyValue(key='frame', value=str(frame))])]))

    simulator.create_timer(0.5, advance)
    if frames_arrive:
        simulator.create_timer(0.1, lambda: particles.publish(MarkerArray()))
    warned = lambda: any('nothing received' in w for w in logger.warnings)  # noqa: E731
    try:
        if frames_arrive:
            deadline = time.monotonic() + 5.0
            spin_until(executor, lambda: time.monotonic() > deadline or warned(), timeout=15.0)
        else:
            spin_until(executor, warned, timeout=15.0)
    finally:
        executor.shutdown()
        recorder.destroy_node()
        simulator.destroy_node()
    if frames_arrive:
        assert not warned() and frame >= 240, logger.warnings
        return
    warning = next(w for w in logger.warnings if 'nothing received' in w)
    assert warning.startswith('/particles: nothing received for ') and 'particle_sim: /simulator advances' in warning

"""The player node: publishes a recorded bag's topics at the recorded pace, with the QoS stored in the bag."""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock as ClockMessage

from .recorder import message_class
from .run import node_logger, run_node

USAGE = """usage: ros2 run particle_sim play BAG [--rate R] [--loop] [--start S] [--topics T ...] [--clock [HZ]]
       .venv/bin/play BAG [...]        (a machine with ROS from PyPI: in place of `ros2 bag play`)

Publishes the topics of a recorded bag (the recorder's, or any rosbag2 MCAP or SQLite bag rosbags reads)
at the pace they were recorded, each with the QoS its publishers offered (stored in the bag), so RViz,
Foxglove or your own node can watch a recording. Ctrl-C stops it; at the end it exits, or starts again
with --loop.

  --rate R       play R times as fast (default 1.0)
  --loop         start again at the end
  --start S      skip the first S seconds of the bag
  --topics T...  only these topics (default all)
  --clock [HZ]   also publish /clock from the bag's timeline, HZ times a wall second (default 40), so that
                 nodes with use_sim_time:=true follow the bag's time
  --delay S      wait S seconds before the first message, for subscribers to be discovered (default 0.5)"""


def stored_qos(connection: Any) -> QoSProfile:
    """The QoS a recorded topic's publishers offered (reliable / transient local only if all of them did)."""
    offered = getattr(connection.ext, 'offered_qos_profiles', None) or []
    reliable = bool(offered) and all(q.reliability.value == ReliabilityPolicy.RELIABLE.value for q in offered)
    latched = bool(offered) and all(q.durability.value == DurabilityPolicy.TRANSIENT_LOCAL.value for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max([q.depth for q in offered] + [10]),
                      reliability=(ReliabilityPolicy.BEST_EFFORT if offered and not reliable
                                   else ReliabilityPolicy.RELIABLE),
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class PlayerNode(Node):
    """Plays ``options.bag`` on a thread of its own; the executor only keeps the node alive for Ctrl-C."""

    def __init__(self, options: argparse.Namespace, **kwargs: Any) -> None:
        super().__init__('player', **kwargs)
        self.options = options
        self.reader = AnyReader([options.bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        self.reader.open()
        wanted = set(options.topics or [c.topic for c in self.reader.connections])
        unknown = wanted - {c.topic for c in self.reader.connections}
        if unknown:
            raise ValueError(f'--topics: {", ".join(sorted(unknown))} not in {options.bag} '
                             f'(it has {", ".join(sorted({c.topic for c in self.reader.connections}))})')
        self.connections = [c for c in self.reader.connections if c.topic in wanted]
        self.publishers_by_topic = {c.topic: self.create_publisher(message_class(c.msgtype), c.topic, stored_qos(c))
                                    for c in self.connections if c.topic not in ('/clock',) or not options.clock}
        self.clock_publisher = self.create_publisher(ClockMessage, '/clock', 10) if options.clock else None
        self.played = 0
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._play, daemon=True)
        self.get_logger().info(f'playing {options.bag}: {", ".join(sorted(wanted))} at {options.rate:g}x'
                               f'{", looping" if options.loop else ""}{", with /clock" if options.clock else ""}')
        self.thread.start()

    def _play(self) -> None:
        start = self.reader.start_time + int(self.options.start * 1e9)
        try:
            if self.stopped.wait(self.options.delay):  # subscribers are discovered before the first message
                return
            while not self.stopped.is_set():
                self._play_once(start)
                if not self.options.loop:
                    break
        finally:
            if not self.stopped.is_set():
                self.get_logger().info(f'played {self.played} messages')
                self.context.try_shutdown()  # the end: the executor returns, the process exits 0

    def _play_once(self, start: int) -> None:
        """One pass: each message at start_wall + (stamp - start) / rate, and /clock ticks between them."""
        wall0 = time.monotonic()
        period = 1.0 / self.options.clock if self.options.clock else None
        next_clock = wall0
        for connection, stamp, data in self.reader.messages(connections=self.connections, start=start):
            due = wall0 + (stamp - start) * 1e-9 / self.options.rate
            while period is not None and next_clock < due:
                if self.stopped.wait(max(next_clock - time.monotonic(), 0.0)):
                    return
                self._publish_clock(start + int((next_clock - wall0) * self.options.rate * 1e9))
                next_clock += period
            if self.stopped.wait(max(due - time.monotonic(), 0.0)):
                return
            publisher = self.publishers_by_topic.get(connection.topic)
            if publisher is not None:
                publisher.publish(bytes(data))
                self.played += 1

    def _publish_clock(self, stamp_ns: int) -> None:
        assert self.clock_publisher is not None
        self.clock_publisher.publish(ClockMessage(clock=Time(nanoseconds=stamp_ns).to_msg()))

    def destroy_node(self) -> None:
        """Stop the playing thread, say how far it got, close the bag, then destroy the node."""
        self.stopped.set()
        if self.thread.is_alive():
            self.thread.join(timeout=5.0)
        node_logger(self).info(f'stopped after {self.played} messages')
        self.reader.close()
        super().destroy_node()


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='play', usage=USAGE.split('\n\n')[0].removeprefix('usage: '),
                                     description='Publish a recorded bag at its recorded pace.')
    parser.add_argument('bag', type=Path)
    parser.add_argument('--rate', type=float, default=1.0)
    parser.add_argument('--loop', action='store_true')
    parser.add_argument('--start', type=float, default=0.0)
    parser.add_argument('--topics', nargs='+')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=None)
    parser.add_argument('--delay', type=float, default=0.5)
    options = parser.parse_args(argv)
    if not options.rate > 0 or not options.start >= 0 or not options.delay >= 0 or \
            (options.clock is not None and not options.clock > 0):
        parser.error('--rate and --clock must be positive, --start and --delay at least 0')
    if not (options.bag / 'metadata.yaml').is_file() and not options.bag.is_file():
        parser.error(f'{options.bag}: not a bag folder (no metadata.yaml; cut short? reindex {options.bag})')
    return options


def main(args: list[str] | None = None) -> None:
    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '-h' in user_args or '--help' in user_args:
        print(USAGE)
        raise SystemExit(0)
    options = parse(user_args)
    # threads=2: run_node's own signal handling, so that Ctrl-C never shuts the context under the playing thread
    raise SystemExit(run_node(lambda **kwargs: PlayerNode(options, **kwargs), USAGE, argv, threads=2))


if __name__ == '__main__':
    main()

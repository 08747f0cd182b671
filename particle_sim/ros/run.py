"""The console-script side of every node: --help without ROS, then init, spin, and a quiet exit."""
from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ..core.scene import SceneError

if TYPE_CHECKING:
    from rclpy.node import Node


def run_node(node_factory: Callable[..., Node], usage: str, args: list[str] | None = None, threads: int = 1) -> int:
    """Print ``usage`` for -h/--help; else spin the node until Ctrl-C or SIGTERM and return 0.

    ``threads`` > 1 spins a multi-threaded executor, for nodes whose callback groups may run side by side.
    A bad scene or parameter at start-up ends with one clear line and exit code 1, no traceback.
    """
    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '-h' in user_args or '--help' in user_args:
        print(usage)
        return 0
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from .memory import keep_freed_memory

    keep_freed_memory()  # once per process, before the first large message
    # rclpy's handler shuts the context down at once, from the signal, under a callback or a take in flight (a
    # SIGSEGV at exit, in CI runs: a multi-threaded simulator, and a recorder stopped and resumed). Here a signal
    # during start-up (a first compile can take a minute) stops it at once; once spinning, a signal only asks the
    # spin to end between callbacks, and then the executor, the node and the context go, in order.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    handle_signals(_interrupt)
    node = None
    executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
    try:
        node = node_factory()
        executor.add_node(node)
        handle_signals(lambda *_: stop.set())
        while rclpy.ok() and not stop.is_set():  # wakes at least every 0.2 s to see a signal
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (SceneError, ValueError, OSError, ImportError, ParameterException) as error:  # OSError: e.g. a full disk
        print(f'error: {error}', file=sys.stderr)
        return 1
    except Exception:
        if rclpy.ok():
            raise
        # SIGTERM shut the context down while the executor was waiting: a clean stop, too.
    finally:
        executor.shutdown(timeout_sec=5.0)
        pool = getattr(executor, '_executor', None)  # rclpy's shutdown does not wait for its thread pool
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)  # callbacks in flight end before the node goes
        if node is not None:
            node.destroy_node()  # each node releases what it holds there (the recorder closes its bag)
        rclpy.try_shutdown()
    return 0


def handle_signals(handler: Callable) -> None:
    """Call ``handler`` on SIGTERM and SIGINT alike: a service manager's stop is a user's Ctrl-C."""
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, handler)


def _interrupt(signum: int, frame: Any) -> None:
    """SIGINT or SIGTERM while a node starts: stop it there, as Ctrl-C does."""
    raise KeyboardInterrupt


def node_logger(node: Node) -> Any:
    """A logger for the last lines of a node: after Ctrl-C /rosout is gone, so this one only prints."""
    import rclpy.logging

    return rclpy.logging.get_logger(f'particle_sim.{node.get_name()}')

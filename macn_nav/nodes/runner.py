"""
The Jazzy ``main()`` shape shared by every node: init, spin, stop on signals, clean up.

rclpy's own signal handlers shut the context down before we can speak, so the nodes install
their own for SIGINT and SIGTERM: spinning stops, the node's ``on_shutdown()`` (the policy's final
zero Twist) runs while publishers still work, then the node is destroyed.
"""

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions


class StopRequested(Exception):
    """Raised inside spin by SIGINT or SIGTERM."""


def _raise_stop(signum, frame):
    raise StopRequested(signal.Signals(signum).name)


def run(node_factory, args=None) -> int:
    """
    Construct the node, spin it until a signal, shut it down; returns the exit code.

    A node that cannot start (a bad parameter, a broken checkpoint) logs one line saying why and
    the process exits with 2.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop_signals = (signal.SIGINT, signal.SIGTERM)
    for sig in stop_signals:
        signal.signal(sig, _raise_stop)
    node = None
    code = 0
    try:
        node = node_factory()
        rclpy.spin(node)
    except (StopRequested, KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:  # noqa: B902 - any start-up failure is reported, not traced
        if node is None:
            print(f'[FATAL] cannot start: {type(error).__name__}: {error}', file=sys.stderr,
                  flush=True)
            code = 2
        else:
            raise
    finally:
        # A second Ctrl-C must not cut the final zero Twist short; SIGKILL still works.
        for sig in stop_signals:
            signal.signal(sig, signal.SIG_IGN)
        if node is not None:
            on_shutdown = getattr(node, 'on_shutdown', None)
            if on_shutdown is not None:
                on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main_for(node_factory):
    """Make a console-script ``main(args=None)`` for ``node_factory``."""
    def main(args=None):
        sys.exit(run(node_factory, args))
    main.__doc__ = f'Run {getattr(node_factory, "__name__", "the node")} until interrupted.'
    return main

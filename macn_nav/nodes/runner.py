"""
The Jazzy ``main()`` shape shared by every node: init, spin, stop on signals, clean up.

rclpy's own signal handlers shut the context down before we can speak, so the nodes install
their own for SIGINT and SIGTERM, which only set a flag (:func:`flagging_signals`): spinning
stops at the next look at it (within 0.1 s), the node's ``on_exit()`` (or ``on_shutdown()``;
the policy's final zero command) runs while publishers still work, then the node is destroyed.
A lifecycle node names its hook ``on_exit``: ``on_shutdown`` is its shutdown transition.

Once the node is built, everything made so far (torch, numpy, rclpy, the weights: ~180,000
objects) is frozen out of the garbage collector (``gc.freeze``): a full collection otherwise
walks all of them, 45-50 ms holding the GIL on an idle core here and longer beside a learner,
and the control timer waits that long (BENCHMARKS.md, "Control loop over DDS"). A node started
real-time (``macn_robot``'s ``control_priority``) then locks its memory
(:func:`macn_nav.placement.lock_memory`): a reclaimed page costs its loop a disk read.

The policy nodes spin on rclpy's ``EventsExecutor`` (``rclpy.experimental``: C++ event queues
instead of a wait set rebuilt in Python at every wake-up), which takes ~1 ms off each scan's
path through the node (scan -> decision p99 4.2-4.3 ms against 5.9 on one core; BENCHMARKS.md,
"Control loop over DDS"); the other nodes keep the standard ``SingleThreadedExecutor``.

``-h`` / ``--help`` anywhere on the command line (``--ros-args --help`` too) prints what the node
does and its parameters from its params file, and exits before rclpy is initialised: no node,
no DDS participant, no file.
"""

from contextlib import contextmanager
import gc
import inspect
import signal
import sys

from macn_nav.params_files import params_dirs
from macn_nav.placement import lock_memory
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions
import yaml

HELP_FLAGS = ('-h', '--help')

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a node (Ctrl-C, and what process managers send)."""


class StopRequested(Exception):
    """Raised inside spin by SIGINT or SIGTERM."""


def _raise_stop(signum, frame):
    raise StopRequested(signal.Signals(signum).name)


@contextmanager
def _stop_signals_handled_by(handler):
    """Within the block ``handler`` takes SIGINT and SIGTERM; after it they are ignored."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


class StopSignal:
    """Which stop signal arrived: ``name`` is None until SIGINT or SIGTERM sets it."""

    def __init__(self):
        self.name = None

    def record(self, signum, frame):
        """Signal handler: record the signal, raise nothing."""
        self.name = signal.Signals(signum).name


@contextmanager
def flagging_signals():
    """
    Within the block SIGINT and SIGTERM set the yielded :class:`StopSignal`; after it ignored.

    The handler only records the signal. One that raises (:func:`stopping_on_signals`) can
    land while rclpy's C++ code calls back into Python to build a taken message, where pybind11
    turns the exception into ``RuntimeError: Unable to convert call argument`` and the node
    dies with a traceback instead of stopping (seen once under two CPU hogs). Spin with
    :func:`spin_until_stopped`, which looks at the flag between waits.
    """
    stop = StopSignal()
    with _stop_signals_handled_by(stop.record):
        yield stop


def spin_until_stopped(node, stop: StopSignal, period: float = 0.1, events=False) -> None:
    """
    Spin ``node`` until ``stop`` is set (looked at every ``period`` s) or its context ends.

    ``events``: on the ``EventsExecutor`` instead of the ``SingleThreadedExecutor``.
    """
    executor = (EventsExecutor if events else SingleThreadedExecutor)(context=node.context)
    executor.add_node(node)
    try:
        while stop.name is None and rclpy.ok(context=node.context):
            executor.spin_once(timeout_sec=period)
    finally:
        executor.remove_node(node)


@contextmanager
def stopping_on_signals():
    """
    Within the block SIGINT and SIGTERM raise :class:`StopRequested`; after it they are ignored.

    Only for a loop that cannot look at a flag (``macn_bag replay``'s waits); it has the race
    that :func:`flagging_signals` describes.

    Pair it with ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)``: rclpy's
    own handlers shut the context down under a spinning executor, which then fails with an
    ``RCLError`` instead of stopping. Ignoring the signals afterwards lets the clean-up that
    follows (a final zero Twist, closing a bag) run whole; SIGKILL still ends the process.
    """
    with _stop_signals_handled_by(_raise_stop):
        yield


def params_file(name: str):
    """Return the params YAML whose top level configures node ``name``, or None."""
    for folder in params_dirs():
        for path in sorted(folder.glob('*.yaml')):
            try:
                data = yaml.safe_load(path.read_text())
            except (OSError, yaml.YAMLError):
                continue
            if isinstance(data, dict) and isinstance(data.get(name), dict) and \
                    'ros__parameters' in data[name]:
                return path
    return None


def node_help(node_factory, name: str, section: str = None) -> str:
    """
    Return the ``--help`` text of node ``name``: its module docstring and its params file.

    ``section``: the params file's top-level key of the node (default ``name``).
    """
    module = sys.modules.get(getattr(node_factory, '__module__', ''))
    about = inspect.cleandoc(getattr(module, '__doc__', None) or '').replace('``', '')
    lines = [f'usage: {name} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] '
             '[-r FROM:=TO ...]]', '', about, '']
    path = params_file(section or name)
    if path is None:
        lines.append('Parameters: no params file configures this node.')
    else:
        lines += [f'Parameters and their defaults ({path}):', '']
        lines += ['    ' + line if line.strip() else '' for line in
                  path.read_text().rstrip().splitlines()]
    lines += ['', 'Set parameters one by one, or all from a params file (an edited copy of the '
              'one above), and remap topics:', f'    {name} --ros-args -p NAME:=VALUE [-p ...]',
              f'    {name} --ros-args --params-file {path or "FILE"}',
              f'    {name} --ros-args -r FROM:=TO']
    return '\n'.join(lines)


def spin_node(node_factory, args=None, name=None, section=None, events=False) -> int:
    """
    Construct the node, spin it until a signal, shut it down; returns the exit code.

    ``args``: the command line (default ``sys.argv``); with ``-h`` or ``--help`` in it, print
    :func:`node_help` for ``name`` (its params under ``section``) and return 0. ROS arguments
    that rcl refuses, or a node that cannot start (a bad parameter, a broken checkpoint), print
    one line saying why and return 2. ``events``: spin on the ``EventsExecutor``.
    """
    argv = sys.argv if args is None else args
    name = name or getattr(node_factory, '__name__', 'node')
    if any(arg in HELP_FLAGS for arg in argv):
        print(node_help(node_factory, name, section))
        return 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except (rclpy_implementation.UnknownROSArgsError, rclpy_implementation.RCLError) as error:
        print(f'{name}: bad ROS arguments: {error} (see {name} --help)', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        with flagging_signals() as stop:
            node = node_factory()
            gc.freeze()
            node.get_logger().info(f'{gc.get_freeze_count()} start-up objects frozen out of the '
                                   'garbage collector')
            locking = lock_memory()  # None: not real-time
            if locking is not None:
                locked, outcome = locking
                if locked:
                    node.get_logger().info(outcome)
                else:
                    node.get_logger().warn(outcome)
            spin_until_stopped(node, stop, events=events)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:  # noqa: B902 - any start-up failure is reported, not traced
        if node is None:
            print(f'[FATAL] cannot start: {type(error).__name__}: {error}', file=sys.stderr,
                  flush=True)
            code = 2
        else:
            raise
    finally:
        if node is not None:
            on_exit = getattr(node, 'on_exit', None) or getattr(node, 'on_shutdown', None)
            if on_exit is not None:
                on_exit()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main_for(node_factory, name=None, section=None, events=False):
    """
    Make a console-script ``main(args=None)`` for ``node_factory``.

    ``name``: the executable's (and node's) name, which its params file configures; default
    the last part of the factory's module name (``macn_nav.nodes.policy_node`` ->
    ``policy_node``), also when that module runs as ``python -m``. ``section``: the params
    file's key of the node when its node name is not ``name``. ``events``: spin on the
    ``EventsExecutor`` (the policy nodes).
    """
    module = sys.modules.get(getattr(node_factory, '__module__', ''))
    spec = getattr(module, '__spec__', None)
    name = name or getattr(spec, 'name', getattr(module, '__name__', 'node')).rsplit('.', 1)[-1]

    def main(args=None):
        sys.exit(spin_node(node_factory, args, name, section, events))
    main.__doc__ = f'Run {getattr(node_factory, "__name__", "the node")} until interrupted.'
    return main

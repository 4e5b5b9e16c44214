"""Every console script answers ``-h`` / ``--help`` with a useful text and starts nothing."""

import ast
import importlib.util
from pathlib import Path
import subprocess
import sys

from geometry_msgs.msg import Twist
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

from ros_harness import REPO_ROOT, ros_environment  # noqa: I100 - test helper module


def console_scripts():
    """``(name, module, function)`` of each entry of setup.py's CONSOLE_SCRIPTS."""
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'CONSOLE_SCRIPTS':
            entries = [entry.split('=') for entry in ast.literal_eval(node.value)]
            return [(name.strip(), *target.strip().split(':')) for name, target in entries]
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS')


def is_node(module, function):
    """Whether the entry point is a ROS node's ``main = main_for(...)`` (read, not imported)."""
    tree = ast.parse(Path(importlib.util.find_spec(module).origin).read_text())
    return any(isinstance(node, ast.Assign) and any(getattr(target, 'id', None) == function
                                                    for target in node.targets)
               and isinstance(node.value, ast.Call)
               and getattr(node.value.func, 'id', None) == 'main_for' for node in tree.body)


SCRIPTS = console_scripts()
NODES = [script for script in SCRIPTS if is_node(*script[1:])]


def run_quietly(script, arguments, cwd, ros_domain, ros_node):
    """
    Run a console script's entry point as its installed script does; returns the result.

    Meanwhile the probe watches the script's domain: a node in the graph, or anything on
    cmd_vel or scan, means the script started instead of answering.
    """
    name, module, function = script
    heard, nodes = [], set()
    ros_node.node.create_subscription(Twist, 'cmd_vel', heard.append, 10)
    ros_node.node.create_subscription(LaserScan, 'scan', heard.append, qos_profile_sensor_data)
    code = (f'import sys; from {module} import {function} as main; sys.argv[0] = {name!r}; '
            'sys.exit(main())')
    process = subprocess.Popen([sys.executable, '-c', code, *arguments], cwd=cwd,
                               env=ros_environment(ros_domain), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)

    def over():
        nodes.update(set(ros_node.node.get_node_names()) - {ros_node.node.get_name()})
        return process.poll() is not None or nodes or heard
    try:
        ros_node.spin_until(over, timeout=120.0)
    finally:
        running = process.poll() is None
        if running:
            process.kill()
        out, err = process.communicate()
    command = f'{name} {" ".join(arguments)}'
    sent = sorted({type(message).__name__ for message in heard})
    assert not nodes and not heard, f'{command} started the nodes {nodes}, sent {sent}\n{err}'
    assert not running, f'{command} did not exit\n{out}\n{err}'
    assert list(Path(cwd).iterdir()) == [], f'{name} wrote files'
    assert 'Traceback' not in out + err, out + err
    return process.returncode, out, err


@pytest.mark.parametrize('script', SCRIPTS, ids=[script[0] for script in SCRIPTS])
def test_help_explains_the_script_and_starts_nothing(script, tmp_path, ros_domain, ros_node):
    code, out, err = run_quietly(script, ['--help'], tmp_path, ros_domain, ros_node)
    assert code == 0, out + err
    name = script[0]
    assert out.startswith(f'usage: {name}'), out
    assert len(out.splitlines()) >= 5, out
    if script in NODES:
        assert f'{name} --ros-args -p NAME:=VALUE' in out and '--params-file' in out, out
        assert 'Parameters and their defaults' in out and 'ros__parameters' in out, out


@pytest.mark.parametrize('script', NODES, ids=[script[0] for script in NODES])
def test_a_node_given_ros_args_help_prints_the_help(script, tmp_path, ros_domain, ros_node):
    code, out, err = run_quietly(script, ['--ros-args', '--help'], tmp_path, ros_domain,
                                 ros_node)
    assert code == 0 and out.startswith(f'usage: {script[0]}'), out + err


SHORT = [NODES[0], next(script for script in SCRIPTS if script not in NODES)]


@pytest.mark.parametrize('script', SHORT, ids=[script[0] for script in SHORT])
def test_dash_h_is_help_too(script, tmp_path, ros_domain, ros_node):
    code, out, err = run_quietly(script, ['-h'], tmp_path, ros_domain, ros_node)
    assert code == 0 and out.startswith(f'usage: {script[0]}'), out + err


def test_a_node_refuses_unknown_ros_arguments_in_one_line(tmp_path, ros_domain, ros_node):
    code, out, err = run_quietly(NODES[0], ['--ros-args', '--colour'], tmp_path, ros_domain,
                                 ros_node)
    assert code == 2 and out == '', out + err
    mine = [line for line in err.splitlines() if line.startswith(f'{NODES[0][0]}: ')]
    assert len(mine) == 1 and '--colour' in mine[0] and '--help' in mine[0], err

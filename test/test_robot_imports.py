"""
The robot never imports the simulator: no pybullet, Gymnasium or sim_bridge behind its modules.

Each robot-side module (every module of ``macn_nav.nodes`` and the core modules that hold what the
robot reads of a world) is imported alone in a fresh interpreter, which then lists what of the
simulator got loaded.
"""

import json
import pkgutil
import subprocess
import sys

import macn_nav.nodes
import pytest

SIMULATOR = ('pybullet', 'gymnasium', 'sim_bridge')
NODE_MODULES = sorted(f'macn_nav.nodes.{info.name}'
                      for info in pkgutil.iter_modules(macn_nav.nodes.__path__))
CORE_MODULES = ['macn_nav.goal', 'macn_nav.robot', 'macn_nav.tasks']


def loaded_simulator_modules(module: str):
    """Import ``module`` in a fresh interpreter; returns the simulator's top-level names loaded."""
    code = (f'import importlib, json, sys; importlib.import_module({module!r}); '
            f'print(json.dumps(sorted({{name.split(".")[0] for name in sys.modules}} & '
            f'{set(SIMULATOR)!r})))')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def test_every_robot_executable_is_covered():
    names = {module.rsplit('.', 1)[1] for module in NODE_MODULES}
    assert names >= {'policy_node', 'goal_checker', 'learner_node', 'scan_doctor',
                     'bag_recorder', 'bag_player', 'runner'}


@pytest.mark.parametrize('module', NODE_MODULES + CORE_MODULES)
def test_importing_a_robot_module_loads_no_simulator(module):
    assert loaded_simulator_modules(module) == []

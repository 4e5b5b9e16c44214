"""
The robot never imports the simulator, and its control path never imports torch.

Every robot-side module (every module of ``macn_nav.nodes`` and the core modules that hold what
the robot reads of a world) is imported, one after the other, in one fresh interpreter, which
lists after each import what of the simulator and of torch that import loaded: a module that
pulls one in is named, whichever imports came before it. The policy nodes come first, so what
they load is theirs alone: they drive from the checkpoint's arrays in numpy and start without
torch (~1.7 s of start-up and its memory).
"""

import json
import pkgutil
import subprocess
import sys

import macn_nav.nodes

SIMULATOR = ('pybullet', 'gymnasium', 'sim_bridge')
CONTROL_PATH = ['macn_nav.nodes.policy_node', 'macn_nav.nodes.managed_policy_node']
NODE_MODULES = sorted(f'macn_nav.nodes.{info.name}'
                      for info in pkgutil.iter_modules(macn_nav.nodes.__path__))
CORE_MODULES = ['macn_nav.goal', 'macn_nav.robot', 'macn_nav.tasks']
WATCHED = SIMULATOR + ('torch',)


def loaded_by_each(modules):
    """Import ``modules`` in order in a fresh interpreter; the watched names each one loaded."""
    code = f"""
import importlib, json, sys
def watched():
    return {{name.split('.')[0] for name in sys.modules}} & {set(WATCHED)!r}
loaded = {{}}
for module in {modules!r}:
    before = watched()
    importlib.import_module(module)
    loaded[module] = sorted(watched() - before)
print(json.dumps(loaded))
"""
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def test_every_robot_executable_is_covered():
    names = {module.rsplit('.', 1)[1] for module in NODE_MODULES}
    assert names >= {'policy_node', 'managed_policy_node', 'goal_checker', 'learner_node',
                     'scan_doctor', 'bag_recorder', 'bag_player', 'runner'}


def test_no_robot_module_loads_the_simulator_and_the_policy_nodes_load_no_torch():
    modules = CONTROL_PATH + [module for module in NODE_MODULES + CORE_MODULES
                              if module not in CONTROL_PATH]
    loaded = loaded_by_each(modules)
    assert {module: names for module, names in loaded.items()
            if set(names) & set(SIMULATOR)} == {}
    assert {module: loaded[module] for module in CONTROL_PATH} == {
        module: [] for module in CONTROL_PATH}
    assert any('torch' in names for names in loaded.values()), 'the learner has torch'

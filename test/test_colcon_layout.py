"""``colcon build`` of this package gives the layout ``ros2 run macn_nav <exe>`` relies on."""

import ast
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

import pytest

from ros_harness import NodeProcess, REPO_ROOT

# A colcon build and installed executables: process level, like the DDS tests.
pytestmark = pytest.mark.ros

PACKAGE_FILES = ['package.xml', 'setup.py', 'setup.cfg', 'resource', 'params', 'launch',
                 'macn_nav', 'sim_bridge']


def console_scripts():
    """List the names in setup.py's CONSOLE_SCRIPTS (``name = module:function``)."""
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'CONSOLE_SCRIPTS':
            return [entry.split('=')[0].strip() for entry in ast.literal_eval(node.value)]
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """Build a copy of the package with colcon (the source tree stays untouched)."""
    if shutil.which('colcon', path=os.path.dirname(sys.executable)) is None:
        pytest.skip('colcon is not installed in this environment')
    workspace = tmp_path_factory.mktemp('ws')
    source = workspace / 'src' / 'macn_nav'
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        path = REPO_ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name,
                            ignore=shutil.ignore_patterns('__pycache__', '*.egg-info'))
        elif path.exists():
            shutil.copy2(path, source / name)
    colcon = os.path.join(os.path.dirname(sys.executable), 'colcon')
    result = subprocess.run(
        [colcon, '--log-base', 'log', 'build', '--base-paths', 'src', '--event-handlers',
         'console_direct+'], cwd=workspace, capture_output=True, text=True, timeout=300,
        env={**os.environ, 'COLCON_HOME': str(workspace / '.colcon')})
    assert result.returncode == 0, result.stdout + result.stderr
    return workspace / 'install' / 'macn_nav'


def test_every_console_script_is_in_lib_package(install):
    names = console_scripts()
    assert names, 'no console scripts declared'
    for name in names:
        executable = install / 'lib' / 'macn_nav' / name
        assert executable.is_file() and os.access(executable, os.X_OK), name


def test_share_has_manifest_params_and_ament_marker(install):
    share = install / 'share'
    assert (share / 'macn_nav' / 'package.xml').is_file()
    params = sorted(path.name for path in (share / 'macn_nav' / 'params').glob('*.yaml'))
    assert params == sorted(path.name for path in (REPO_ROOT / 'params').glob('*.yaml'))
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'macn_nav').is_file()


def test_ament_index_resolves_the_install_like_ros2_run(install):
    # ros2 run: prefix = get_package_prefix(pkg); executable = prefix/lib/pkg/name.
    probe = ('from ament_index_python.packages import get_package_prefix as prefix, '
             'get_package_share_directory as share; '
             "print(prefix('macn_nav')); print(share('macn_nav'))")
    env = {**os.environ, 'AMENT_PREFIX_PATH': f'{install}{os.pathsep}{sys.prefix}'}
    result = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True,
                            text=True, check=True)
    prefix, share = result.stdout.split()
    assert Path(prefix) == install and Path(share) == install / 'share' / 'macn_nav'


def test_installed_executable_runs_from_the_install_alone(install, ros_domain, tmp_path):
    site_packages = next(install.glob('lib/python3*/site-packages'))
    env = {'PYTHONPATH': str(site_packages),
           'AMENT_PREFIX_PATH': f'{install}{os.pathsep}{sys.prefix}'}
    executable = install / 'lib' / 'macn_nav' / 'scan_doctor'
    # Run outside the repository so that the source tree cannot be imported by accident.
    node = NodeProcess([executable, '--ros-args', '-p', 'report_period:=0.2'], ros_domain,
                       env=env, cwd=tmp_path)
    try:
        node.wait_for_line(r'no scan received on /scan', timeout=30.0)
        assert str(site_packages) in subprocess.run(
            [sys.executable, '-c', 'import macn_nav; print(macn_nav.__file__)'],
            env={**os.environ, **env}, cwd=tmp_path, capture_output=True, text=True).stdout
    finally:
        assert node.stop(signal.SIGINT) == 0, node.log()

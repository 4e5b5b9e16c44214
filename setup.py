"""ament_python package setup for macn_nav (and the sim_bridge simulator package)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'macn_nav'

# One entry per executable: `ros2 run macn_nav <name>` resolves lib/macn_nav/<name>.
CONSOLE_SCRIPTS = [
    'scan_doctor = macn_nav.nodes.scan_doctor:main',
    'macn_bag = macn_nav.cli.bag:main',
    'goal_checker = macn_nav.nodes.goal_checker:main',
    'sim_bridge = sim_bridge.node:main',
    'policy_node = macn_nav.nodes.policy_node:main',
    'managed_policy_node = macn_nav.nodes.managed_policy_node:main',
    'macn_bringup = macn_nav.cli.bringup:main',
    'macn_robot = macn_nav.cli.robot:main',
    'learner_node = macn_nav.nodes.learner_node:main',
    'macn_train = macn_nav.cli.train:main',
    'macn_eval = macn_nav.cli.evaluate:main',
    'macn_learn_bag = macn_nav.nodes.learner_node:bag_main',
    'macn_sweep = macn_nav.cli.sweep:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['macn_nav', 'macn_nav.*', 'sim_bridge', 'sim_bridge.*']),
    package_data={PACKAGE: ['weights/*.safetensors']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/params', glob('params/*.yaml') + glob('params/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='macn_nav maintainers',
    maintainer_email='maintainers@macn-nav.invalid',
    description='Memory-augmented actor-critic lidar navigation for ROS 2 Jazzy.',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis']},
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)

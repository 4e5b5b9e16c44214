"""Fixtures shared by every test: a leased ROS domain per test, node processes, an rclpy node."""

import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.dirname(__file__))

from ros_harness import DomainLease, NodeProcess, RosNode, SHARED_DIR  # noqa: E402, I100

# Set before anything imports rclpy, so that no DDS participant of this process ever discovers
# beyond loopback or shares a domain with another test process.
_PROCESS_LEASE = DomainLease()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(_PROCESS_LEASE.domain_id)
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


def pytest_unconfigure(config):
    _PROCESS_LEASE.close()  # the process's lease, given back as pytest ends (not left to exit)


PROCESS_FIXTURES = frozenset({'launch', 'ros_node', 'ros_domain'})
"""Fixtures that put real DDS participants or node processes into a test."""


def pytest_collection_modifyitems(config, items):
    """
    Mark every test that touches DDS as ``ros`` (process level); run ``long`` modules first.

    ``make unit`` runs ``-m 'not ros'``: the ROS-free core alone. A module whose tests are
    process level without these fixtures says so with ``pytestmark = pytest.mark.ros``.
    ``make test`` hands whole modules to two workers in collection order; a minute-long module
    taken last would leave one worker idle while the other finishes it.
    """
    for item in items:
        if PROCESS_FIXTURES.intersection(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.ros)
    items.sort(key=lambda item: item.get_closest_marker('long') is None)  # stable: order kept


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Run torch on one thread: deterministic, and two would stall each other on 2 busy cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def ros_domain():
    """Lease a ROS_DOMAIN_ID that no other running test uses."""
    lease = DomainLease()
    yield lease.domain_id
    lease.close()


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Remember each phase's outcome so fixtures can show node logs on failure."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'report_{report.when}', report)


@pytest.fixture
def launch(request, ros_domain):
    """Start executables in this test's domain; stop them afterwards, printing logs on failure."""
    started = []

    def start(argv, name=None, ready_line=None, timeout=30.0, env=None, stop_timeout=10.0):
        """``stop_timeout``: SIGINT to SIGKILL at the end (a launcher: above its own stop's)."""
        process = NodeProcess(argv, ros_domain, name=name, env=env)
        started.append((process, stop_timeout))
        if ready_line is not None:
            process.wait_for_line(ready_line, timeout=timeout)
        return process

    yield start
    for process, stop_timeout in started:
        process.stop(timeout=stop_timeout)
    failed = getattr(request.node, 'report_call', None)
    if failed is not None and failed.failed:
        for process, _ in started:
            print(f'----- log of {process.name} -----\n{process.log()}')


@pytest.fixture
def ros_node(ros_domain):
    """Give the test an in-process rclpy node in its own domain."""
    node = RosNode(ros_domain)
    yield node
    node.close()


@pytest.fixture
def shared_dir():
    """Locate ``../shared`` beside the repository; skip when a user's clone lacks it."""
    if not SHARED_DIR.is_dir():
        pytest.skip('../shared is not present')
    return SHARED_DIR

"""
DDS traffic in tests stays on loopback.

A round trip inside a private network namespace sends nothing on its only non-loopback link,
while the same run with discovery beyond localhost does (the control).

The namespace and its veth pair are made by the test and removed afterwards; nothing in it can
reach another host. Needs root and iproute2, so it skips on a user's unprivileged machine.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import uuid

import pytest

NODES = Path(__file__).parent / 'nodes'


def _ip(*args, namespace=None):
    prefix = ['ip', 'netns', 'exec', namespace] if namespace else []
    return subprocess.run(prefix + ['ip', *args], check=True, capture_output=True, text=True)


@pytest.fixture
def namespace():
    """Make a network namespace with loopback and one veth pair (192.0.2.0/24, TEST-NET-1)."""
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.skip('needs root and iproute2 to make a network namespace')
    name = f'macn_{uuid.uuid4().hex[:8]}'
    try:
        _ip('netns', 'add', name)
    except subprocess.CalledProcessError as error:
        pytest.skip(f'cannot make a network namespace: {error.stderr.strip()}')
    try:
        _ip('link', 'set', 'lo', 'up', namespace=name)
        _ip('link', 'add', 'veth0', 'type', 'veth', 'peer', 'name', 'veth1', namespace=name)
        for index, device in enumerate(('veth0', 'veth1')):
            subprocess.run(['ip', 'netns', 'exec', name, 'sysctl', '-q', '-w',
                            f'net.ipv6.conf.{device}.disable_ipv6=1'], check=True)
            _ip('addr', 'add', f'192.0.2.{index + 1}/24', 'dev', device, namespace=name)
            _ip('link', 'set', device, 'up', 'multicast', 'on', namespace=name)
        yield name
    finally:
        subprocess.run(['ip', 'netns', 'del', name], check=False)


def _veth_packets(namespace):
    counts = 0
    for device in ('veth0', 'veth1'):
        stats = subprocess.run(
            ['ip', 'netns', 'exec', namespace, 'cat',
             f'/sys/class/net/{device}/statistics/tx_packets'],
            check=True, capture_output=True, text=True)
        counts += int(stats.stdout)
    return counts


def _round_trip(launch, namespace, discovery_range):
    inside = ['ip', 'netns', 'exec', namespace, sys.executable]
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': discovery_range}
    launch(inside + [NODES / 'scan_twist_peer.py'], name='peer', ready_line='peer ready', env=env)
    listener = launch(inside + [NODES / 'scan_listener.py', '3'], name='listener', env=env)
    listener.wait_for_line(r'scan received 3 beams=100', timeout=30.0)
    return _veth_packets(namespace)


def test_localhost_discovery_sends_nothing_beyond_loopback(launch, namespace):
    before = _veth_packets(namespace)
    assert _round_trip(launch, namespace, 'LOCALHOST') == before


def test_control_subnet_discovery_is_seen_on_the_link(launch, namespace):
    # Without this, the test above could pass because the counters never move at all.
    assert _round_trip(launch, namespace, 'SUBNET') > 0

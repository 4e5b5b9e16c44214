"""
DDS traffic in tests stays on loopback.

A round trip inside a private network namespace sends nothing on its only non-loopback link,
while the same run with discovery beyond localhost does (the control). The shipped UDP-only Fast
DDS profile (``params/fastdds_udp_only.xml``) keeps shared memory out of a participant, which
LOCALHOST discovery always maps (the control for that check), and what ``placement.real_time``
gives a real-time process under LOCALHOST (``params/fastdds_loopback_udp.xml`` with
``SYSTEM_DEFAULT`` discovery) reaches LOCALHOST peers over loopback UDP alone.

The namespace and its veth pair are made by the test and removed afterwards; nothing in it can
reach another host. Needs root and iproute2, so it skips on a user's unprivileged machine.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import uuid

from macn_nav.placement import PROFILE_VARIABLES, real_time_environment
import pytest
from ros_harness import shared_memory_files  # noqa: I100 - test helper module

NODES = Path(__file__).parent / 'nodes'
UDP_ONLY_PROFILE = Path(__file__).parents[1] / 'params' / 'fastdds_udp_only.xml'
LOOPBACK_PROFILE = Path(__file__).parents[1] / 'params' / 'fastdds_loopback_udp.xml'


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


def _round_trip(launch, namespace, discovery_range, env=None, peer_prefix=()):
    """Start a scan publisher (through ``peer_prefix``) and a listener in ``namespace``."""
    inside = ['ip', 'netns', 'exec', namespace]
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': discovery_range, **(env or {})}
    peer = launch(inside + [*peer_prefix, sys.executable, NODES / 'scan_twist_peer.py'],
                  name='peer', ready_line='peer ready', env=env)
    listener = launch(inside + [sys.executable, NODES / 'scan_listener.py', '3'],
                      name='listener', env=env)
    listener.wait_for_line(r'scan received 3 beams=100', timeout=30.0)
    return peer


def _shared_memory_segments(process):
    """Fast DDS shared-memory files mapped by a running process (``ip netns exec`` execs it)."""
    return shared_memory_files(process.process.pid)


def test_localhost_discovery_sends_nothing_beyond_loopback(launch, namespace):
    before = _veth_packets(namespace)
    _round_trip(launch, namespace, 'LOCALHOST')
    assert _veth_packets(namespace) == before


def test_control_subnet_discovery_is_seen_on_the_link(launch, namespace):
    # Without this, the test above could pass because the counters never move at all.
    _round_trip(launch, namespace, 'SUBNET')
    assert _veth_packets(namespace) > 0


def test_the_udp_only_profile_keeps_shared_memory_out(launch, namespace):
    peer = _round_trip(launch, namespace, 'SUBNET',
                       env={'FASTRTPS_DEFAULT_PROFILES_FILE': str(UDP_ONLY_PROFILE)})
    assert _shared_memory_segments(peer) == set()


def test_control_localhost_discovery_maps_shared_memory(launch, namespace):
    # rmw_fastrtps adds its shared-memory transport under LOCALHOST, even with the profile.
    peer = _round_trip(launch, namespace, 'LOCALHOST',
                       env={'FASTRTPS_DEFAULT_PROFILES_FILE': str(UDP_ONLY_PROFILE)})
    assert _shared_memory_segments(peer)


def test_a_real_time_process_reaches_localhost_peers_over_loopback_udp_alone(
        launch, namespace, monkeypatch):
    # The publisher in the environment placement.real_time gives the policy under LOCALHOST,
    # the listener a LOCALHOST node: no send of the control loop can wait on a shared-memory
    # port (eProsima/Fast-DDS#6535), and nothing leaves loopback.
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    for variable in PROFILE_VARIABLES:
        monkeypatch.delenv(variable, raising=False)
    prefix = ['env', *real_time_environment()]
    assert f'FASTRTPS_DEFAULT_PROFILES_FILE={LOOPBACK_PROFILE}' in prefix
    before = _veth_packets(namespace)
    peer = _round_trip(launch, namespace, 'LOCALHOST', peer_prefix=prefix)
    assert _veth_packets(namespace) == before
    assert _shared_memory_segments(peer) == set()
